// flight_log: canopy-fw's ULog flight log (--ulog FILE), also canopy-linux's (linux-aarch64
// compiles this file in: `program` and `hardware` name the binary in messages and the log's
// ver_hw). Owns the wiring of firmware/ulog to the flight core on a host board: every Hub topic the default profile names is a logger
// source (copied from the topic when it has news, right before Logger::tick()), the parameter
// store is logged at start and on change, and vehicle_status transitions (arming, mode,
// failsafe) become logged strings. Contract: add task() to the core before FlightCore::init()
// (the writer: a `log` slot at kDrainHz, low priority, that does nothing until the log is open);
// open() before the first step (a path that cannot be created fails there); tick() after each
// step's chain; finish() at exit. A sink failure stops logging only (said once on stderr, kept in stats()).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "boards/sitl/sitl.hpp"
#include "drivers/ulog_file/ulog_file.hpp"
#include "firmware/flight/flight.hpp"
#include "firmware/ulog/ulog.hpp"

namespace canopy::boards::sitl {

class FlightLog {
 public:
  static constexpr std::size_t kRingBytes = 1u << 16;       // 1.5 s at the default profile
  static constexpr std::size_t kMaxTopicBytes = 128;        // largest Hub message (checked)
  static constexpr uint32_t kDrainHz = 50;                  // the writer's slot rate
  static constexpr uint32_t kDrainBudgetUs = 2000;          // a file write per slot (overrun above)

  // Adds the profile's topics, the parameters and the INFO keys, creates `path` and writes the
  // definitions. false with `error` naming the path and the cause.
  bool open(const std::string& path, flight::FlightCore& core, std::string& error,
            const char* program = "canopy-fw", const char* hardware = "SITL");
  bool is_open() const { return open_; }
  void tick(uint64_t now_us);    // producer: after the gyro chain of a step
  // The writer's scheduler slot ("log"): ring -> file, off the gyro chain.
  scheduler::TaskDef task();
  void finish(uint64_t now_us);
  void fill_summary(RunSummary& s) const;

 private:
  static void on_status_text(void* ctx, bool warning, const char* text);
  void drain(const scheduler::TaskTick& tick);
  void report_stop();

  flight::FlightCore* core_ = nullptr;
  ulog::Logger logger_;
  ulog_file::FileSink sink_;
  std::string path_;
  const char* program_ = "canopy-fw";
  bool open_ = false;
  bool stop_reported_ = false;
  ulog::HubSources<topics::Hub, kMaxTopicBytes> sources_;
  flight::StatusTexts status_texts_;
  uint64_t text_time_us_ = 0;
};

}  // namespace canopy::boards::sitl
