// console: a Betaflight-style command line over hal::Console, shared by SITL and boards: line
// editing, a bounded line buffer, a tokeniser, a fixed command table and the built-in commands.
// Never allocates, blocks or throws; any byte sequence gives output or an error line, never a
// crash. Not for ISRs: call poll() from a scheduler task (see scheduler_task()).
//
// Built-ins: help, version, get [name], set name = value | set name value, save,
// defaults [nosave], tasks [reset]. Everything else is registered by the application.
//
// One poll() (one CLI job) runs at most one line, and long listings (help, get, get PART, tasks)
// are written kRowsPerPoll rows per poll, so no job formats a whole table (the `tasks` table at
// once is ~1 ms of an M4); the next line is read only once the listing is done (busy()), and the
// prompt follows it. An application command's plain Handler runs whole in its job.
// execute() writes a listing whole (setup lines, tests).
//
// Registering a command (the vehicle/app owner does this for status, arm, disarm):
//   void arm_cmd(void* ctx, canopy::console::Args args, canopy::console::Output& out) {
//     auto* vehicle = static_cast<Vehicle*>(ctx);
//     if (!args.empty()) { out.error("arm takes no arguments"); return; }
//     if (auto r = vehicle->request_arm(); !r) { out.error("arm refused: %s", reason(r.error())); return; }
//     out.println("armed");
//   }
//   cli.register_command({"arm", "arm the motors (pre-arm checks apply)", arm_cmd, &vehicle});
// - args are the tokens after the command name (std::string_view into the line, valid only
//   during the call); '=' is always its own token. At most kMaxArgs tokens per line.
// - Names are matched case-insensitively, must be 1..kMaxCommandName chars of [a-z0-9_-], and
//   cannot shadow a built-in. Strings (name, help) must outlive the Cli (string literals).
// - Report problems with out.error(...), which prints "error: ..." and counts it.
// - set_write_guard() lets the app refuse set/save/defaults (e.g. while armed) with a reason.
#pragma once

#include <cstdarg>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/params/params.hpp"
#include "firmware/scheduler/scheduler.hpp"

namespace canopy::console {

inline constexpr std::size_t kLineCapacity = 128;      // characters per line, excluding the EOL
inline constexpr std::size_t kMaxArgs = 8;             // tokens after the command name
inline constexpr std::size_t kMaxCommands = 24;        // application commands
inline constexpr std::size_t kMaxCommandName = 16;
inline constexpr std::size_t kOutputBufferSize = 256;  // longest single print()
inline constexpr std::size_t kMaxBytesPerPoll = 256;   // bounds the time one poll() takes
inline constexpr std::size_t kMaxEscapeLength = 8;     // terminal escape sequences are skipped
// Rows of a listing per poll(): a `tasks` row or a float parameter's line is at most ~11,000 M4
// instructions (88 us at 8 ns each under QEMU -icount shift=3, docs/boards.md), under the
// ~100 us a background job may take.
inline constexpr std::size_t kRowsPerPoll = 1;
inline constexpr std::size_t kMaxCommandRows = 256;   // a RowHandler's listing ends here (bounds execute())

// Formatting helper: printf-style into a fixed buffer, then to the console. Output longer than
// kOutputBufferSize - 1 is cut and marked with "..." (and counted), never overruns.
class Output {
 public:
  explicit Output(hal::Console& sink) : sink_(&sink) {}
  void write(std::string_view text);
  void print(const char* fmt, ...) __attribute__((format(printf, 2, 3)));
  void println(const char* fmt, ...) __attribute__((format(printf, 2, 3)));  // adds "\r\n"
  void error(const char* fmt, ...) __attribute__((format(printf, 2, 3)));    // "error: ...\r\n"
  uint32_t errors() const { return errors_.value; }
  uint32_t truncations() const { return truncations_.value; }

 private:
  void vprint(const char* fmt, va_list ap);
  hal::Console* sink_;
  SaturatingCounter errors_;
  SaturatingCounter truncations_;
};

using Args = std::span<const std::string_view>;
using Handler = void (*)(void* ctx, Args args, Output& out);
// A command whose output is a listing (takes no arguments): writes its row `row` (from 0) and
// returns whether another row follows. The CLI calls it once per poll, so each CLI job formats
// one row, as for the built-in listings.
using RowHandler = bool (*)(void* ctx, std::size_t row, Output& out);

struct Command {
  const char* name = nullptr;
  const char* help = "";
  Handler handler = nullptr;
  void* ctx = nullptr;
  RowHandler rows = nullptr;   // instead of handler: a listing command
};

enum class Error : uint8_t { kTableFull, kBadName, kDuplicateName, kNoHandler };
const char* to_string(Error e);

// Returns nullptr to allow a parameter change, or the reason to refuse it ("vehicle is armed").
using WriteGuard = const char* (*)(void* ctx);

class Cli {
 public:
  struct Config {
    const char* version = "canopy";  // printed by `version`
    const char* prompt = "# ";
    bool echo = true;                // echo typed characters (terminals); off for scripted input
  };

  explicit Cli(hal::Console& console) : Cli(console, Config{}) {}
  Cli(hal::Console& console, const Config& config);

  Status<Error> register_command(const Command& command);
  // Optional collaborators; built-ins that need a missing one print an error saying so.
  void attach_params(params::ParamStore* store, hal::Storage* storage) {
    params_ = store;
    storage_ = storage;
  }
  void attach_scheduler(scheduler::Scheduler* s) { scheduler_ = s; }
  void set_write_guard(WriteGuard guard, void* ctx) {
    guard_ = guard;
    guard_ctx_ = ctx;
  }

  // Prints a one-line banner and the prompt.
  void greet();
  // Writes the next kRowsPerPoll rows of a listing in progress; otherwise reads up to
  // kMaxBytesPerPoll pending bytes from the console and handles them, up to and including one
  // line end (one command per poll). Returns the number of complete lines handled (0 or 1).
  std::size_t poll();
  // True while a listing is being written (its rows still to come, input waits).
  bool busy() const { return listing_ != Listing::kNone; }
  // Handles one received byte (line editing; runs the line on CR or LF).
  void feed(char c);
  // Tokenises and runs one line (no echo, no prompt). Over-long or bad lines give an error.
  void execute(std::string_view line);

  // Adapter for a scheduler periodic task: ctx is the Cli.
  static void scheduler_task(void* cli, const scheduler::TaskTick& tick);

  uint32_t lines() const { return lines_.value; }
  uint32_t errors() const { return out_.errors(); }
  std::size_t command_count() const { return count_; }

 private:
  enum class Esc : uint8_t { kNone, kEsc, kCsi };
  enum class Listing : uint8_t { kNone, kHelp, kParams, kParamsMatching, kParamDetail, kTasks, kCommand };
  void end_of_line();
  void dispatch(std::string_view line);
  void start_listing(Listing l);
  // Writes up to `rows` rows of the listing; ends it (and prints the prompt if one is owed).
  void continue_listing(std::size_t rows);
  void listing_row();               // the row next_row_, then moves on
  std::size_t listing_rows() const;  // rows of the listing in progress
  void skip_to_match();             // kParamsMatching: next_row_ to the next name containing match_
  void prompt();
  void echo(std::string_view s);
  bool writes_allowed(const char* what);
  const Command* find(std::string_view name) const;

  void cmd_help(Args args);
  void cmd_version(Args args);
  void cmd_get(Args args);
  void cmd_set(Args args);
  void cmd_save(Args args);
  void cmd_defaults(Args args);
  void cmd_tasks(Args args);
  void print_param_line(std::size_t index, std::size_t line);   // 0 value, 1 type/default/range, 2 description

  hal::Console* console_;
  Config config_;
  Output out_;
  Command commands_[kMaxCommands]{};
  std::size_t count_ = 0;
  params::ParamStore* params_ = nullptr;
  hal::Storage* storage_ = nullptr;
  scheduler::Scheduler* scheduler_ = nullptr;
  WriteGuard guard_ = nullptr;
  void* guard_ctx_ = nullptr;

  char line_[kLineCapacity]{};
  std::size_t len_ = 0;
  bool overflow_ = false;
  bool have_bad_byte_ = false;
  uint8_t bad_byte_ = 0;
  std::size_t bad_column_ = 0;
  bool last_was_cr_ = false;
  Esc esc_ = Esc::kNone;
  std::size_t esc_len_ = 0;
  SaturatingCounter lines_;

  Listing listing_ = Listing::kNone;
  std::size_t next_row_ = 0;
  char match_[params::kMaxNameLength + 1]{};   // kParamsMatching: the name part, copied from the line
  std::size_t detail_index_ = 0;         // kParamDetail: the parameter
  const Command* listing_command_ = nullptr;   // kCommand: its rows
  bool command_more_ = false;            // kCommand: the last row said another follows
  std::size_t match_len_ = 0;
  bool prompt_owed_ = false;             // the line came from poll(): prompt after the listing
};

}  // namespace canopy::console
