// MatekF405 composition root: clocks, time base, drivers from the board definition, the
// portable FlightCore, and the main loop. The only file of the board that touches hardware
// through DirectMmio; everything it wires is tested on the host against register fakes.
#include <array>
#include <cstdint>
#include <cstdio>

#include "boards/matekf405/board.hpp"
#include "boards/matekf405/ccm.hpp"
#include "boards/matekf405/flight_log.hpp"
#include "boards/matekf405/mavlink_link.hpp"
#include "boards/matekf405/network.hpp"
#include "boards/matekf405/stack.hpp"
#include "drivers/bxcan/bxcan.hpp"
#include "drivers/dronecan_node/dronecan_node.hpp"
#include "drivers/hil/hil.hpp"
#include "drivers/imu/imu.hpp"
#include "drivers/spi_nor/spi_nor.hpp"
#include "drivers/stm32/stm32.hpp"
#include "drivers/stm32_flash/stm32_flash.hpp"
#include "drivers/stm32_frame_uart/stm32_frame_uart.hpp"
#include "drivers/stm32_spi/stm32_spi.hpp"
#include "drivers/stm32_timer/stm32_timer.hpp"
#include "drivers/stm32_usart/stm32_usart.hpp"
#include "firmware/base/base.hpp"
#include "firmware/flight/flight.hpp"

namespace {
using namespace canopy;
using boards::matekf405::kBoard;

constexpr uint32_t kFaultMagic = 0xFA017EDu;
constexpr std::size_t kFaultFileChars = 48;
constexpr uint64_t kFlushSettleUs = 200'000;   // no parameter write for this long -> flush
constexpr uint64_t kFlushRetryUs = 10'000'000;  // after a failed flush
constexpr uint64_t kHilWindowUs = 300'000;      // boot window for the host's HIL request
constexpr std::size_t kLineChars = 256;       // one console line at boot
constexpr std::size_t kNoFlashChars = 112;      // why the flight log has no flash chip
// QEMU's netduinoplus2 models no RCC: its registers read 0, where silicon always shows at least
// HSION|HSIRDY in RCC_CR after the HSI fallback. The machine clocks SysTick from its fixed
// 168 MHz core clock (under -icount, 2^shift ns of virtual time per instruction), so the board
// takes that clock tree for its time base and dividers when RCC is absent.
constexpr uint32_t kRccCr = 0x00;
constexpr uint32_t kEmulatorSysclkHz = 168'000'000;
constexpr uint32_t kEmulatorPclk1Hz = 42'000'000;
constexpr uint32_t kEmulatorPclk2Hz = 84'000'000;
// One call of the network task: one Cortex-M4 unit (<= max_unit_macs(); the frame's
// quantisation is units too), the least step() runs. The scheduler makes as many calls per
// background slice as it expects to fit before the 1 kHz chain is next due (scheduler.hpp),
// so the unit is the grain of that fit (docs/boards.md measures it).
constexpr uint64_t kNetworkSliceUnits = 1;
// Priority of the camera link's receive interrupt: below SysTick, above the console (6).
constexpr uint8_t kCameraIrqPriority = 5;
// QEMU's serial model moves one byte per turn of its main loop, which a busy host stalls for
// milliseconds at a time: in the emulator a frame ends as truncated only after this much
// silence (the co-processor on a real board streams a frame without pauses: 5 ms there).
constexpr uint64_t kEmulatorFrameByteGapUs = 250'000;

// What the host asked for at boot: hil::kRequest ("HIL\r"), or the prefix "HIL" with flags
// before the '\r': 'D' deadlines (hil::kRequestDeadline), 'F' frames by semihosting
// (hil::kRequestFrames).
struct HilRequest {
  bool hil = false;
  bool deadline = false;
  bool frames = false;
};
HilRequest hil_requested(stm32::UsartConsole& console, const hal::Clock& clock) {
  constexpr std::size_t kPrefix = sizeof(hil::kRequest) - 2;   // "HIL"
  constexpr std::size_t kMaxFlags = 2;
  std::size_t matched = 0, flags = 0;
  HilRequest r;
  const uint64_t end = clock.now_us() + kHilWindowUs;
  while (clock.now_us() < end) {
    char c = 0;
    if (console.read(std::span<char>(&c, 1)) == 0) {
      __asm volatile("wfi");
      continue;
    }
    if (matched < kPrefix) {
      matched = (c == hil::kRequest[matched]) ? matched + 1 : (c == hil::kRequest[0] ? 1 : 0);
      r = HilRequest{};
      flags = 0;
    } else if (c == '\r') {
      r.hil = true;
      return r;
    } else if (flags < kMaxFlags && (c == 'D' || c == 'F')) {
      (c == 'D' ? r.deadline : r.frames) = true;
      ++flags;
    } else {
      matched = (c == hil::kRequest[0]) ? 1 : 0;
      r = HilRequest{};
      flags = 0;
    }
  }
  return HilRequest{};
}

// ARM semihosting (emulator only: the host asked for it with hil::kRequestFrames; on silicon
// without a debugger the bkpt faults). One call: operation in r0, parameter block in r1.
constexpr int kSysOpen = 0x01;
constexpr int kSysRead = 0x06;
constexpr int kSysGetCmdline = 0x15;
constexpr int kSemihostReadBinary = 1;   // fopen "rb"
constexpr std::size_t kCmdlineChars = 200;
constexpr std::size_t kFrameChunk = 512;
int semihost(int op, void* block) {
  register int r0 __asm("r0") = op;
  register void* r1 __asm("r1") = block;
  __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}
// Opens the file named after the first space of QEMU's -append line (the kernel name comes
// first). -1 when there is none or it cannot be opened.
int open_frame_channel() {
  static char cmdline[kCmdlineChars];
  uint32_t block[2] = {reinterpret_cast<uint32_t>(cmdline), kCmdlineChars - 1};
  if (semihost(kSysGetCmdline, block) != 0) return -1;
  const std::size_t n = block[1] < kCmdlineChars ? block[1] : kCmdlineChars - 1;
  cmdline[n] = '\0';
  std::size_t at = 0;
  while (at < n && cmdline[at] != ' ') ++at;
  if (at + 1 >= n) return -1;
  const char* path = cmdline + at + 1;
  std::size_t len = 0;
  while (path[len] != '\0') ++len;
  uint32_t open_block[3] = {reinterpret_cast<uint32_t>(path), kSemihostReadBinary, static_cast<uint32_t>(len)};
  return semihost(kSysOpen, open_block);
}
// Reads `bytes` from the frame channel into the camera link's receiver; false on a short read.
bool read_frame_channel(int fd, uint32_t bytes, stm32::FrameUart& camera) {
  static uint8_t chunk[kFrameChunk];
  while (bytes > 0) {
    const uint32_t want = bytes < kFrameChunk ? bytes : kFrameChunk;
    uint32_t block[3] = {static_cast<uint32_t>(fd), reinterpret_cast<uint32_t>(chunk), want};
    const int not_read = semihost(kSysRead, block);
    if (not_read != 0) return false;
    camera.feed(std::span<const uint8_t>(chunk, want));
    bytes -= want;
  }
  return true;
}

// Before lockstep the host may send CLI lines ("set NAME = VALUE\r", as canopy-fw's --set),
// ended by an empty line; each waits at most kHilSetupLineUs of board time. The board echoes
// each with the CLI's answer (`answers`, the core's console) on one line:
// "HIL setup: LINE -> ANSWER" (an "error: ..." answer names a refused line). At most
// kMaxHilSetupLines lines of kHilSetupChars.
constexpr uint64_t kHilSetupLineUs = 2'000'000;
constexpr std::size_t kMaxHilSetupLines = 16;
constexpr std::size_t kHilSetupChars = 96;
void run_hil_setup(flight::FlightCore& core, stm32::UsartConsole& console, hil::CliConsole& answers,
                   const hal::Clock& clock) {
  char line[kHilSetupChars];
  for (std::size_t k = 0; k < kMaxHilSetupLines; ++k) {
    std::size_t n = 0;
    const uint64_t end = clock.now_us() + kHilSetupLineUs;
    bool done = false;
    while (!done && clock.now_us() < end) {
      char c = 0;
      if (console.read(std::span<char>(&c, 1)) == 0) {
        __asm volatile("wfi");
        continue;
      }
      if (c == '\r') {
        done = true;
      } else if (c != '\n' && n + 1 < sizeof line) {
        line[n++] = c;
      }
    }
    if (!done || n == 0) return;   // silence or the empty line: setup is over
    line[n] = '\0';
    answers.discard_output();
    core.execute_line(std::string_view(line, n));
    console.write("HIL setup: ");
    console.write(line);
    console.write(" -> ");
    char chunk[hil::kTextMaxChars];
    bool line_ended = false;   // the answer's lines are joined by "; "
    for (std::size_t c = answers.take_output(chunk); c > 0; c = answers.take_output(chunk)) {   // <= 2 KB
      for (std::size_t i = 0; i < c; ++i) {
        if (chunk[i] == '\r' || chunk[i] == '\n') {
          line_ended = true;
          continue;
        }
        if (line_ended) console.write("; ");
        line_ended = false;
        console.write(std::span<const char>(&chunk[i], 1));
      }
    }
    console.write("\r\n");
  }
}

// A clock the camera link reads through: the board's SysTick, or in HIL the lockstep clock
// (frames carry the simulator's capture times).
class LinkClock final : public hal::Clock {
 public:
  uint64_t now_us() const override { return clock_->now_us(); }
  void use(const hal::Clock& c) { clock_ = &c; }
 private:
  const hal::Clock* clock_ = nullptr;
};

// Where a HIL step's board time goes (deadline mode): the longest step's lockstep part (the
// chain and the tasks due at the sample, the frames back) and its background part, and the
// first kLateRecords late steps with the step before them (what made them late).
constexpr std::size_t kLateRecords = 8;
struct HilWork {
  struct Late {
    uint64_t t_us, late_us;
    uint32_t prev_lockstep_us, prev_background_us;
  };
  uint32_t max_step_us = 0, max_lockstep_us = 0, max_background_us = 0;
  uint32_t last_lockstep_us = 0, last_background_us = 0;
  std::array<Late, kLateRecords> late{};
  std::size_t late_count = 0;
  void note_start(uint64_t t_us, uint64_t started_us) {
    if (started_us > t_us && late_count < kLateRecords) {
      late[late_count++] = {t_us, started_us - t_us, last_lockstep_us, last_background_us};
    }
  }
  void note_end(uint64_t lockstep_us, uint64_t background_us) {
    last_lockstep_us = static_cast<uint32_t>(lockstep_us);
    last_background_us = static_cast<uint32_t>(background_us);
    if (last_lockstep_us > max_lockstep_us) max_lockstep_us = last_lockstep_us;
    if (last_background_us > max_background_us) max_background_us = last_background_us;
    if (last_lockstep_us + last_background_us > max_step_us) max_step_us = last_lockstep_us + last_background_us;
  }
};

// The answer to a HIL Query frame: hil::kSummaryPrefix and one JSON object on one line, with
// the keys of canopy-fw's --summary that the launcher reads (shutdown, tasks, network).
void print_hil_summary(const flight::FlightCore& core, stm32::UsartConsole& console, uint64_t steps,
                       uint64_t t_us, uint64_t late_steps, uint64_t max_late_us, const HilWork& work) {
  char buf[192];
  auto put = [&](const char* fmt, auto... args) {
    std::snprintf(buf, sizeof buf, fmt, args...);
    console.write(buf);
  };
  console.write(hil::kSummaryPrefix);
  put("{\"version\":1,\"board\":\"%s\",\"shutdown\":{\"steps\":%lu,\"sim_time_us\":%lu},", kBoard.name,
      static_cast<unsigned long>(steps), static_cast<unsigned long>(t_us));
  put("\"stack\":{\"used_bytes\":%u,\"reserved_bytes\":%u},", static_cast<unsigned>(boards::matekf405::stack_used_bytes()),
      static_cast<unsigned>(boards::matekf405::stack_reserved_bytes()));
  put("\"deadline\":{\"steps\":%lu,\"late_steps\":%lu,\"max_late_us\":%lu,", static_cast<unsigned long>(steps),
      static_cast<unsigned long>(late_steps), static_cast<unsigned long>(max_late_us));
  put("\"max_step_us\":%lu,\"max_lockstep_us\":%lu,\"max_background_us\":%lu,\"late\":[",
      static_cast<unsigned long>(work.max_step_us), static_cast<unsigned long>(work.max_lockstep_us),
      static_cast<unsigned long>(work.max_background_us));
  for (std::size_t i = 0; i < work.late_count; ++i) {  // [t_us, late_us, step before: lockstep_us, background_us]
    const HilWork::Late& l = work.late[i];
    put("%s[%lu,%lu,%lu,%lu]", i == 0 ? "" : ",", static_cast<unsigned long>(l.t_us),
        static_cast<unsigned long>(l.late_us), static_cast<unsigned long>(l.prev_lockstep_us),
        static_cast<unsigned long>(l.prev_background_us));
  }
  put("]},\"tasks\":{");
  const scheduler::Scheduler& sch = core.scheduler();
  for (std::size_t i = 0; i < sch.task_count(); ++i) {
    const scheduler::TaskStats& st = sch.stats(i);
    put("%s\"%s\":{\"runs\":%lu,\"jobs\":%lu,\"overruns\":%lu,\"late\":%lu,\"missed\":%lu,\"max_us\":%lu,"
        "\"avg_us\":%lu}",
        i == 0 ? "" : ",", sch.task(i).name, static_cast<unsigned long>(st.runs.value),
        static_cast<unsigned long>(st.jobs.value), static_cast<unsigned long>(st.overruns.value),
        static_cast<unsigned long>(st.late.value), static_cast<unsigned long>(st.missed.value),
        static_cast<unsigned long>(st.max_exec_us), static_cast<unsigned long>(st.avg_exec_us()));
  }
  const flight::NetworkStatus& ns = core.network_status();
  put("},\"network\":{\"present\":%s,\"frames\":%lu,\"inferences\":%lu,\"accepted\":%lu,\"rejected\":%lu,",
      ns.present ? "true" : "false", static_cast<unsigned long>(ns.frames.value),
      static_cast<unsigned long>(ns.inferences.value), static_cast<unsigned long>(ns.accepted.value),
      static_cast<unsigned long>(ns.rejected.value));
  put("\"no_frame\":%lu,\"camera_faults\":%lu,\"engine_errors\":%lu,\"aborted\":%lu,\"last_slices\":%lu}}\r\n",
      static_cast<unsigned long>(ns.no_frame.value), static_cast<unsigned long>(ns.camera_faults.value),
      static_cast<unsigned long>(ns.engine_errors.value), static_cast<unsigned long>(ns.aborted.value),
      static_cast<unsigned long>(ns.last_job_slices));
}

// Lockstep on host-supplied samples: one Motors frame back per Sample frame (Aux frames feed
// the slower sensors first; a Query frame gets the summary line). Never returns.
// The camera link (null when it did not start) is polled on every turn, as in the main loop.
// With `cpu` (deadline mode) each step's own time on the board's SysTick clock delays the next
// step's start (hil::Devices::Clock).
// Background work in a HIL step ends this long (board time) before the next sample is due:
// what the step still does after it (its end, a clock read). The scheduler starts a call only
// when it expects it to end by then (scheduler.hpp, run_background_until).
constexpr uint64_t kHilStepTailUs = 10;
// The network on this board gives one output every ~184 ms of board time (-icount shift=3),
// 233-387 ms after its frame's capture (mean 361: the frame a job takes waited in the camera
// link during the job before): under the guidance's default age limit (300 ms, three 10 Hz
// periods) every output is stale on arrival and the vehicle holds. With frames (autonomous
// HIL) the board raises the limit to 500 ms; canopy-hil's --set lines come after it
// (docs/boards.md measures the flight).
constexpr char kHilNetworkAgeSetup[] = "set auto_max_age_ms = 500";
// A gap between samples longer than the slowest loop's period is no period (the first sample).
constexpr uint64_t kMaxHilPeriodUs = scheduler::kUsPerSecond / scheduler::kMinLoopRateHz;
// frame_fd >= 0: Frame frames announce camera-link bytes on the semihosting channel, and each
// network output goes back as a Network frame before the step's Motors frame.
// `cli` is the core's console: Cli frames feed it, its output leaves in Text frames (hil.hpp).
[[noreturn]] void run_hil(flight::FlightCore& core, hil::Devices& hd, stm32::UsartConsole& console,
                          hil::CliConsole& cli, stm32::Watchdog& watchdog, stm32::FrameUart* camera,
                          const hal::Clock* cpu, int frame_fd) {
  hil::SampleParser parser;
  std::array<char, 64> rx{};
  std::array<uint8_t, hil::kMotorsBytes> tx{};
  std::array<uint8_t, hil::kNetworkBytes> ntx{};
  std::array<uint8_t, hil::kTextMaxBytes> ttx{};
  std::string_view cli_line;
  hil::Aux aux;
  uint64_t steps = 0;
  uint32_t frame_bytes = 0;
  uint32_t sent_inferences = 0;
  uint64_t last_sample_us = 0;
  HilWork work;
  // Deadline mode: the tasks' first pass before the first sample, so that the stages apply
  // the parameters the HIL setup changed (the estimator's and filters' configuration, ~500 us
  // of board time) before the first step, not inside it (the chain waits for its sample).
  // Plain HIL keeps the host build's schedule step for step (BoardHil test).
  if (cpu != nullptr) core.run_until(hd.clock.now_us());
  for (;;) {
    watchdog.kick();
    if (camera != nullptr) camera->poll();
    const std::size_t n = console.read(rx);
    if (n == 0) {
      __asm volatile("wfi");
      continue;
    }
    for (std::size_t i = 0; i < n; ++i) {
      const bool sample = parser.push(static_cast<uint8_t>(rx[i]));
      if (parser.take_aux(aux)) hd.apply(aux);
      if (parser.take_cli(cli_line) && !cli.push_line(cli_line)) cli.write("error: CLI input full, line dropped\r\n");
      // A short read leaves a frame incomplete: the receiver drops it by its own checks.
      if (parser.take_frame(frame_bytes) && frame_fd >= 0 && camera != nullptr) {
        (void)read_frame_channel(frame_fd, frame_bytes, *camera);
      }
      if (parser.take_query()) print_hil_summary(core, console, steps, hd.clock.now_us(), hd.clock.late_steps(),
                                                  hd.clock.max_lateness_us(), work);
      if (!sample) continue;
      const hil::Sample& s = parser.sample();
      const uint64_t work_start = cpu != nullptr ? cpu->now_us() : 0;
      hd.apply(s);
      if (cpu != nullptr) work.note_start(s.t_us, hd.clock.now_us());
      core.on_gyro_sample(s.t_us);
      core.run_until(hd.clock.now_us());
      ++steps;
      const flight::NetworkStatus& ns = core.network_status();
      if (frame_fd >= 0 && ns.inferences.value != sent_inferences) {
        sent_inferences = ns.inferences.value;
        hil::NetworkOutput no;
        no.frame_us = ns.last_frame_us;
        for (std::size_t k = 0; k < hil::kNetworkOutputs; ++k) no.v[k] = ns.last_outputs[k];
        no.result = ns.last_result;
        hil::encode(no, ntx);
        console.write(std::span<const char>(reinterpret_cast<const char*>(ntx.data()), ntx.size()));
      }
      if (const std::size_t tn = cli.take_text(ttx); tn > 0) {   // the CLI's output, a chunk a step
        console.write(std::span<const char>(reinterpret_cast<const char*>(ttx.data()), tn));
      }
      hil::encode(hd.motors(), tx);
      console.write(std::span<const char>(reinterpret_cast<const char*>(tx.data()), tx.size()));
      // The rest of the step's period goes to background work (the network's job), as the
      // main loop's idle passes do on the board: what is expected to end before the next
      // sample (at t + period; this step started at the lockstep clock's now, t or later).
      const uint64_t period = s.t_us > last_sample_us ? s.t_us - last_sample_us : 0;
      last_sample_us = s.t_us;
      const uint64_t next_sample_us = s.t_us + period;
      const uint64_t started_us = hd.clock.now_us();
      const uint64_t lockstep_end = cpu != nullptr ? cpu->now_us() : 0;
      if (cpu != nullptr && period > 0 && period <= kMaxHilPeriodUs && next_sample_us > started_us + kHilStepTailUs) {
        (void)core.scheduler().run_background_until(work_start + (next_sample_us - started_us - kHilStepTailUs));
      }
      if (cpu != nullptr) {
        const uint64_t end = cpu->now_us();
        work.note_end(lockstep_end - work_start, end - lockstep_end);
        hd.clock.end_step(end - work_start);
      }
    }
  }
}

// Survives a watchdog/software reset (not zeroed by the startup code).
struct FaultRecord {
  uint32_t magic;
  int32_t line;
  char file[kFaultFileChars];
};
__attribute__((section(".noinit"))) FaultRecord g_fault;

stm32::DirectMmio g_mmio;
stm32::UsartConsole g_console(g_mmio, kBoard.console.base);
bool g_console_ready = false;
stm32::SysTickClock* g_clock = nullptr;
stm32::FrameUart* g_camera = nullptr;
stm32::Watchdog* g_watchdog = nullptr;
void kick_watchdog() {
  if (g_watchdog != nullptr) g_watchdog->kick();
}

// What the CLI and the board's messages use: the USART until MAVLink starts, then the serial
// mux that shares the USART with the link (mavlink_link.hpp).
class PortConsole final : public hal::Console {
 public:
  std::size_t read(std::span<char> out) override { return mux != nullptr ? mux->read(out) : g_console.read(out); }
  void write(std::span<const char> text) override {
    if (mux != nullptr) {
      mux->write(text);
    } else {
      g_console.write(text);
    }
  }
  serial_mux::SerialMux* mux = nullptr;
} g_port;

void print(const char* s) {
  std::size_t n = 0;
  while (s[n] != '\0') ++n;
  if (g_console_ready) g_port.write(std::span<const char>(s, n));
}
template <typename... A>
void printf_line(const char* fmt, A... args) {
  char line[kLineChars];
  std::snprintf(line, sizeof line, fmt, args...);
  print(line);
  print("\r\n");
}

// Board state shown by the `board` CLI command.
struct BoardStatus {
  stm32::ClockResult clocks{};
  stm32::ResetCause reset = stm32::ResetCause::kUnknown;
  imu::Chip imu_chip = imu::Chip::kNone;
  const char* imu_error = nullptr;
  const char* can_error = nullptr;
  const char* motor_error = nullptr;
  const char* flash_error = nullptr;
  const char* camera_error = nullptr;
  bool emulated = false;     // RCC absent: the emulator's fixed clock tree is in use
} g_status;
}  // namespace

extern "C" void SysTick_Handler() {
  if (g_clock != nullptr) g_clock->on_tick();
}
extern "C" void USART1_IRQHandler() { g_console.on_irq(); }
extern "C" void USART3_IRQHandler() {
  if (g_camera != nullptr) g_camera->on_irq();
}
extern "C" void HardFault_Handler() {
  g_fault.magic = kFaultMagic;
  g_fault.line = -1;
  g_fault.file[0] = '\0';
  stm32::system_reset(g_mmio);
}

namespace canopy {
// Programmer error: record where, say it, reset (the watchdog would reset us anyway).
[[noreturn]] void assert_failed(const char* file, int line, const char* expr) {
  g_fault.magic = kFaultMagic;
  g_fault.line = line;
  std::size_t i = 0;
  for (; i + 1 < kFaultFileChars && file[i] != '\0'; ++i) g_fault.file[i] = file[i];
  g_fault.file[i] = '\0';
  g_console.write("\r\nassertion failed: ");   // straight to the USART: a reset follows
  g_console.write(expr);
  g_console.write("\r\n");
  stm32::system_reset(g_mmio);
}
}  // namespace canopy

namespace {
constexpr char kBoardHelp[] = "clock source, reset cause, IMU, motors, CAN, camera link, flash, network";
// `stack`: the deepest the stack has been (stack.hpp). Its scan of the painted words below the
// stack (~40 KB) is ~0.6 ms at -icount shift=3: one CLI job over the ~100 us the others keep to,
// so it is a command of its own, not a row of `board`.
constexpr char kStackHelp[] = "deepest stack since reset (scans the painted stack: ~0.6 ms)";
void stack_command(void* ctx, console::Args args, console::Output& out) {
  (void)ctx;
  if (!args.empty()) return out.error("stack takes no arguments");
  out.println("stack: %u B deepest since reset, %u B reserved",
              static_cast<unsigned>(boards::matekf405::stack_used_bytes()),
              static_cast<unsigned>(boards::matekf405::stack_reserved_bytes()));
}

// A console line from text and unsigned numbers without printf; cut at kLineChars.
class LineBuilder {
 public:
  LineBuilder& text(const char* t) {
    for (; *t != '\0' && n_ < sizeof buf_; ++t) buf_[n_++] = *t;
    return *this;
  }
  LineBuilder& number(uint32_t v) {
    char digits[10];
    std::size_t k = 0;
    do {
      digits[k++] = static_cast<char>('0' + v % 10);
      v /= 10;
    } while (v != 0 && k < sizeof digits);
    while (k > 0 && n_ < sizeof buf_) buf_[n_++] = digits[--k];
    return *this;
  }
  std::string_view view() const { return std::string_view(buf_, n_); }
 private:
  char buf_[kLineChars];
  std::size_t n_ = 0;
};

// `board`, a row (one line) per CLI job (console::RowHandler): returns whether a row follows.
bool board_row(void* ctx, std::size_t row, console::Output& out) {
  (void)ctx;
  constexpr std::size_t kRows = 8;   // the cases below
  const auto& s = g_status;
  switch (row) {
    case 0:
      out.println("board %s: sysclk %lu Hz (%s%s%s%s)", kBoard.name, static_cast<unsigned long>(s.clocks.sysclk_hz),
                  s.emulated ? "emulator's fixed clock, RCC not modelled; " : "",
                  s.clocks.source == stm32::ClockSource::kHsePll ? "HSE+PLL" : "HSI",
                  s.clocks.fault == stm32::ClockFault::kNone ? "" : ", fallback: ",
                  s.clocks.fault == stm32::ClockFault::kNone ? "" : stm32::to_string(s.clocks.fault));
      break;
    case 1: out.println("reset cause: %s", stm32::to_string(s.reset)); break;
    case 2: out.println("imu: %s", s.imu_error ? s.imu_error : imu::to_string(s.imu_chip)); break;
    case 3: out.println("motors: %s", s.motor_error ? s.motor_error : "DShot600 on TIM8 CH1-4 (DMA2 S1)"); break;
    case 4: out.println("can: %s", s.can_error ? s.can_error : "CAN1 1 Mbit/s up"); break;
    case 5:
      if (g_camera == nullptr) {
        out.println("camera link: %s", s.camera_error);
      } else {
        // Fourteen counters: appended by hand, not by printf (~50 us each at shift=3), so the
        // row stays one CLI job's worth.
        const frame_link::Counters& c = g_camera->receiver().counters();
        LineBuilder line;
        line.text("camera link: USART3 RX 2 Mbaud (PC11): accepted ").number(c.accepted.value);
        line.text(" missed ").number(c.missed.value).text(" dropped");
        for (std::size_t i = 0; i < frame_link::kDropCount; ++i) {
          line.text(" ").text(frame_link::to_string(static_cast<frame_link::Drop>(i))).text("=").number(c.dropped[i].value);
        }
        line.text(" hw_overruns ").number(g_camera->hw_overruns()).text(" line_errors ").number(g_camera->line_errors());
        out.write(line.view());
        out.write("\r\n");
      }
      break;
    case 6: out.println("params flash: %s", s.flash_error ? s.flash_error : "sector 1 ok"); break;
    case 7: {
      const boards::matekf405::NetworkBoot& net = boards::matekf405::boot_network();
      if (net.engine != nullptr) {
        out.println("network: f405 int8 model, %lu B in flash, arena %lu B, kernels %s",
                    static_cast<unsigned long>(net.model_bytes), static_cast<unsigned long>(net.arena_bytes),
                    nn::Int8Engine::kernels());
      } else {
        out.println("network: %s", net.refusal);
      }
      break;
    }
    default: break;
  }
  return row + 1 < kRows;
}
}  // namespace

extern "C" int canopy_board_main() {
  // ---- clocks and time base ----
  g_status.reset = stm32::read_and_clear_reset_cause(g_mmio);
  g_status.clocks = stm32::configure_clocks(g_mmio, kBoard.clocks);
  const stm32::ClockResult fallback = g_status.clocks;
  g_status.emulated = g_mmio.read32(stm32::addr::kRcc + kRccCr) == 0;
  if (g_status.emulated) {
    stm32::ClockResult& e = g_status.clocks;
    e.sysclk_hz = e.hclk_hz = kEmulatorSysclkHz;
    e.pclk1_hz = kEmulatorPclk1Hz;
    e.pclk2_hz = kEmulatorPclk2Hz;
    e.tim_apb1_hz = 2 * kEmulatorPclk1Hz;
    e.tim_apb2_hz = 2 * kEmulatorPclk2Hz;
  }
  boards::matekf405::init_ccm(g_status.emulated);   // CPU-only buffers (ccm.hpp)
  const stm32::ClockResult& clk = g_status.clocks;
  static stm32::SysTickClock clock(g_mmio, clk.hclk_hz);
  g_clock = &clock;
  clock.start();

  // ---- console first, so every later step can report ----
  stm32::enable_clock(g_mmio, kBoard.console.clock);
  stm32::configure_pin(g_mmio, kBoard.console.tx, stm32::PinMode::kAlternate, kBoard.console.af);
  stm32::configure_pin(g_mmio, kBoard.console.rx, stm32::PinMode::kAlternate, kBoard.console.af);
  g_console_ready = static_cast<bool>(g_console.init(clk.pclk2_hz, kBoard.console.baud));
  stm32::enable_irq(g_mmio, kBoard.console.irq, 6);
  printf_line("\r\nCanopy flight stack on %s (STM32F405), build " __DATE__ " " __TIME__, kBoard.name);
  printf_line("reset cause: %s", stm32::to_string(g_status.reset));
  if (g_fault.magic == kFaultMagic) {
    printf_line("last reset was a fault: %s line %ld", g_fault.line < 0 ? "hard fault" : g_fault.file,
                static_cast<long>(g_fault.line));
    g_fault.magic = 0;
  }
  if (clk.source == stm32::ClockSource::kHsePll) {
    printf_line("clock: HSE %lu Hz -> PLL, sysclk %lu Hz", static_cast<unsigned long>(kBoard.clocks.hse_hz),
                static_cast<unsigned long>(clk.sysclk_hz));
  } else {
    printf_line("clock: %s; falling back to HSI, sysclk %lu Hz", stm32::to_string(clk.fault),
                static_cast<unsigned long>(fallback.sysclk_hz));
  }
  if (g_status.emulated) {
    printf_line("clock: RCC reads 0 (not modelled: an emulator); time base and dividers from its fixed "
                "%lu Hz core clock", static_cast<unsigned long>(clk.sysclk_hz));
  }

  // ---- status LED, watchdog ----
  static stm32::StatusLed led(g_mmio, kBoard.status_led, kBoard.status_led_active_low);
  led.init();
  static stm32::Watchdog watchdog(g_mmio);
  g_watchdog = &watchdog;
  if (!watchdog.start(kBoard.watchdog_ms)) print("watchdog: bad timeout in board definition\r\n");

  // ---- IMU on SPI ----
  const auto& sd = kBoard.imu_spi;
  stm32::enable_clock(g_mmio, sd.clock);
  stm32::configure_pin(g_mmio, sd.sck, stm32::PinMode::kAlternate, sd.af);
  stm32::configure_pin(g_mmio, sd.miso, stm32::PinMode::kAlternate, sd.af);
  stm32::configure_pin(g_mmio, sd.mosi, stm32::PinMode::kAlternate, sd.af);
  static stm32::SpiMaster spi(g_mmio, sd.base, sd.cs);
  spi.init(clk.pclk2_hz);
  imu::Orientation orientation;
  orientation.axis = kBoard.imu_orientation.axis;
  orientation.sign = kBoard.imu_orientation.sign;
  static imu::SpiImu sensor(spi, clock, orientation);
  if (const auto r = sensor.init(sd.max_hz, sd.data_hz); r) {
    g_status.imu_chip = *r;
    printf_line("imu: %s on SPI1", imu::to_string(*r));
  } else {
    g_status.imu_error = imu::to_string(r.error());
    printf_line("imu: %s (read 0x%02x); arming is refused until an IMU works", g_status.imu_error,
                sensor.last_who_am_i());
  }

  // ---- motors: DShot600 on one timer, DMA burst ----
  const auto& md = kBoard.motor_timer;
  stm32::enable_clock(g_mmio, md.timer_clock);
  stm32::enable_clock(g_mmio, md.dma_clock);
  for (const auto& m : md.motors) stm32::configure_pin(g_mmio, m.pin, stm32::PinMode::kAlternate, m.af);
  static stm32::MotorTimer motors(g_mmio);
  stm32::MotorTimerConfig mc;
  mc.protocol = esc::Protocol::kDshot600;
  mc.rate_hz = 1000;
  mc.timer_base = md.timer_base;
  mc.timer_clock_hz = md.on_apb2 ? clk.tim_apb2_hz : clk.tim_apb1_hz;
  mc.advanced_timer = true;
  mc.motor_count = static_cast<uint8_t>(md.motors.size());
  for (std::size_t i = 0; i < md.motors.size(); ++i) mc.channels[i] = md.motors[i].channel;
  mc.dma_base = md.dma_base;
  mc.dma_stream = md.dma_stream;
  mc.dma_channel = md.dma_channel;
  if (const auto r = motors.init(mc); !r) {
    g_status.motor_error = stm32::to_string(r.error());
    printf_line("motors: %s (%s)", g_status.motor_error, esc::to_string(motors.timing_error()));
  } else {
    printf_line("motors: DShot600, bit %lu ticks at %lu Hz", static_cast<unsigned long>(motors.dshot_timing().bit_ticks),
                static_cast<unsigned long>(mc.timer_clock_hz));
  }

  // ---- CAN ----
  const auto& cd = kBoard.can;
  stm32::enable_clock(g_mmio, cd.clock);
  stm32::configure_pin(g_mmio, cd.tx, stm32::PinMode::kAlternate, cd.af);
  stm32::configure_pin(g_mmio, cd.rx, stm32::PinMode::kAlternate, cd.af);
  static bxcan::BxCan can(g_mmio, cd.base);
  if (const auto r = can.init(clk.pclk1_hz, cd.bitrate); !r) {
    g_status.can_error = bxcan::to_string(r.error());
    printf_line("can: %s", g_status.can_error);
  } else {
    printf_line("can: CAN1 up at %lu bit/s", static_cast<unsigned long>(cd.bitrate));
  }

  // ---- parameters in flash sector 1 ----
  static stm32::FlashStorage storage(g_mmio, kBoard.params.address, kBoard.params.size,
                                     kBoard.params.sector);
  storage.init();

  // ---- flight-log flash on SPI3: probed once; without a chip the log stays in RAM ----
  const auto& ld = kBoard.log_flash;
  stm32::enable_clock(g_mmio, ld.clock);
  stm32::configure_pin(g_mmio, ld.sck, stm32::PinMode::kAlternate, ld.af);
  stm32::configure_pin(g_mmio, ld.miso, stm32::PinMode::kAlternate, ld.af);
  stm32::configure_pin(g_mmio, ld.mosi, stm32::PinMode::kAlternate, ld.af);
  static stm32::SpiMaster log_spi(g_mmio, ld.base, ld.cs);
  log_spi.init(clk.pclk1_hz);
  static spi_nor::SpiNor log_chip(log_spi);
  static spi_nor::LogStore log_store(log_chip);
  spi_nor::LogStore* log_flash = nullptr;
  static char no_flash[kNoFlashChars];
  watchdog.kick();
  if (const auto p = log_chip.probe(); !p) {
    if (p.error() == spi_nor::Error::kUnknownChip) {
      std::snprintf(no_flash, sizeof no_flash, "no flash chip on SPI3: JEDEC ID %06lx is none the driver knows",
                    static_cast<unsigned long>(log_chip.jedec_id()));
    } else {
      std::snprintf(no_flash, sizeof no_flash, "no flash chip on SPI3: %s", spi_nor::to_string(p.error()));
    }
  } else if (const auto m = log_store.mount(kick_watchdog); !m) {
    std::snprintf(no_flash, sizeof no_flash, "%s on SPI3: %s (log erase clears it)", log_chip.chip()->name,
                  spi_nor::to_string(m.error()));
  } else {
    log_flash = &log_store;
  }
  printf_line("log flash: %s", log_flash != nullptr ? log_chip.chip()->name : no_flash);

  // ---- the network's model in flash: checked once at boot (a refusal is named, not fatal) ----
  watchdog.kick();
  if (const auto& net = boards::matekf405::boot_network(); net.engine != nullptr) {
    printf_line("network: f405 int8 model ok (%lu B, CRC and topology checked), arena %lu B",
                static_cast<unsigned long>(net.model_bytes), static_cast<unsigned long>(net.arena_bytes));
  } else {
    printf_line("network: %s", net.refusal);
  }

  // ---- camera co-processor frames on USART3 (RX only) ----
  const auto& fd = kBoard.camera_link;
  stm32::enable_clock(g_mmio, fd.clock);
  stm32::configure_pin(g_mmio, fd.rx, stm32::PinMode::kAlternate, fd.af);
  static LinkClock link_clock;
  link_clock.use(clock);
  static stm32::FrameUart camera(g_mmio, fd.base, link_clock);
  frame_link::Config frames;
  if (g_status.emulated) frames.byte_gap_us = kEmulatorFrameByteGapUs;
  if (const auto r = camera.init(clk.pclk1_hz, fd.baud, frames); !r) {
    g_status.camera_error = stm32::to_string(r.error());
    printf_line("camera link: %s; the network has no frames", g_status.camera_error);
  } else {
    g_camera = &camera;
    stm32::enable_irq(g_mmio, fd.irq, kCameraIrqPriority);
    printf_line("camera link: USART3 RX at %lu baud (BRR %lu)", static_cast<unsigned long>(fd.baud),
                static_cast<unsigned long>(camera.brr()));
  }
  nn::Int8Engine* const network = boards::matekf405::boot_network().engine;
  const uint64_t slice_macs = network != nullptr ? kNetworkSliceUnits * network->max_unit_macs() : 0;

  // ---- DroneCAN on CAN1: RC input, magnetometer, rangefinder, flow from CAN nodes ----
  // (motors stay on DShot; with the bus down the node's inputs read as faults)
  static dronecan_node::DroneCanNode node(can);

  // ---- the portable core: on the board's devices, or in hardware-in-the-loop lockstep where the
  // host feeds IMU + sticks and the board answers motors (one core either way: its RAM is the
  // largest block in .bss) ----
  const HilRequest hil_request = hil_requested(g_console, clock);
  const bool hil_mode = hil_request.hil;
  static hil::Devices hd(&motors);
  static hil::CliConsole hil_cli;
  flight::Devices dev;
  flight::Options opt;
  opt.board_name = kBoard.name;
  opt.network_slice_macs = slice_macs;
  dev.camera = g_camera;    // null without a link: autonomous mode holds with its reason
  dev.network = network;    // null after a refusal, likewise
  if (hil_mode) {
    dev.clock = &hd.clock;
    dev.imu = &hd.imu;
    dev.pilot = &hd.pilot;
    dev.mag = &hd.mag;
    dev.range = &hd.range;
    dev.flow = &hd.flow;
    dev.esc = &hd.esc;
    dev.console = &hil_cli;   // the CLI over Cli/Text frames
    dev.measure_clock = &clock;   // task times in the board's own (SysTick) time
    opt.chain_locked_to_imu = true;
    opt.cli_greet = false;
  } else {
    dev.clock = &clock;
    dev.imu = &sensor;
    dev.pilot = &node.pilot_input();
    dev.mag = &node.magnetometer();
    dev.range = &node.rangefinder();
    dev.flow = &node.optical_flow();
    dev.battery = &node.battery();
    dev.esc = &motors;
    dev.console = &g_port;
    dev.storage = &storage;
    opt.cli_echo = true;
  }
  static flight::FlightCore core(dev, opt);
  // The flight log (flight_log.hpp): its writer is a low-priority scheduler slot, added before
  // init(); the log itself starts below, once the parameters are loaded.
  static boards::matekf405::FlightLog flight_log(core, kick_watchdog, log_flash, no_flash);
  if (const auto r = core.add_task(flight_log.task()); !r) {
    printf_line("log: no writer slot: %s", flight::to_string(r.error()));
  }
  if (const auto r = boards::matekf405::add_serial_params(core.params()); !r) {
    printf_line("params: ser_baud not registered: %s", params::to_string(r.error()));
  }
  if (const auto r = core.init(); !r) {
    printf_line("flight core init failed: %s", flight::to_string(r.error()));
  }
  // An inference (~134 ms at 8 ns per instruction) outlasts the 10 Hz slot: the next job starts
  // when one ends, not at every other slot (docs/boards.md).
  (void)core.scheduler().set_back_to_back(core.scheduler().find("network"), true);
  if (hil_mode) {
    const bool deadline = hil_request.deadline;
    int frame_fd = -1;
    if (hil_request.frames && g_status.emulated) {
      frame_fd = open_frame_channel();
      link_clock.use(hd.clock);
    }
    printf_line("HIL mode: lockstep on Sample frames, Motors frames back%s%s",
                deadline ? ", deadlines in board time" : "",
                !hil_request.frames ? "" : frame_fd >= 0 ? ", frames by semihosting" : ", frame channel refused (no -append path)");
    core.execute_line(hil::kSetup);
    if (hil_request.frames) core.execute_line(kHilNetworkAgeSetup);
    if (deadline || hil_request.frames) {   // canopy-hil's requests: setup lines first
      run_hil_setup(core, g_console, hil_cli, clock);
      print("HIL lockstep\r\n");
    }
    (void)core.add_listing_command("board", kBoardHelp, board_row, nullptr);
    (void)core.add_command("stack", kStackHelp, stack_command, nullptr);
    hil_cli.discard_output();   // the setup lines' answers (echoed above), not for the host's console
    run_hil(core, hd, g_console, hil_cli, watchdog, g_camera, deadline ? &clock : nullptr, frame_fd);
  }
  const params::LoadReport& lr = core.load_report();
  printf_line("\r\nparams: %s (%u applied, %u unknown, %u rejected)", params::to_string(lr.status),
              static_cast<unsigned>(lr.applied), static_cast<unsigned>(lr.unknown),
              static_cast<unsigned>(lr.rejected));
  // ---- MAVLink on the console USART, shared with the CLI (mavlink_link.hpp) ----
  const uint32_t baud = boards::matekf405::console_baud(core.params());
  uint32_t line_baud = kBoard.console.baud;
  if (baud != line_baud) {
    printf_line("console: %lu baud (ser_baud); reconnect at that rate", static_cast<unsigned long>(baud));
    if (const auto r = g_console.init(clk.pclk2_hz, baud); r) {
      line_baud = baud;
    } else {
      printf_line("console: %lu baud does not fit the USART's divider; staying at %lu",
                  static_cast<unsigned long>(baud), static_cast<unsigned long>(line_baud));
    }
  }
  serial_mux::SerialMux& mux = boards::matekf405::start_mavlink(core, g_console, line_baud);
  g_port.mux = &mux;
  printf_line("mavlink: on USART1 with the CLI at %lu baud (a MAVLink frame takes the port, %lu s of "
              "silence gives it back)", static_cast<unsigned long>(line_baud),
              static_cast<unsigned long>(serial_mux::kIdleToCliUs / 1'000'000));
  (void)core.add_listing_command("board", kBoardHelp, board_row, nullptr);
  (void)core.add_command("stack", kStackHelp, stack_command, nullptr);
  // ---- the flight log, on the flash chip or in RAM (flight_log.hpp), its memory in CCM ----
  if (const auto r = flight_log.start(clock.now_us(), boards::matekf405::ccm_buffers().flight_log); !r) {
    printf_line("log: not started: %s", ulog::to_string(r.error()));
  } else if (flight_log.on_flash()) {
    printf_line("log: ULog on the %s flash chip, %lu logs before this one", log_chip.chip()->name,
                static_cast<unsigned long>(log_store.log_total() - 1));
  } else {
    printf_line("log: ULog in %sRAM (%u B; %s), `log stream` sends it", g_status.emulated ? "the emulator's " : "",
                static_cast<unsigned>(boards::matekf405::FlightLog::kRamStoreBytes), no_flash);
  }

  // ---- main loop: the scheduler decides, polled without sleeping (as Betaflight's) ----
  // A `wfi` when idle would wake only on the next 1 ms SysTick, while the chain is due at the
  // scheduler's own phase within the tick: every chain start would then be up to a tick late.
  // Parameter flush: kFlushSettleUs after it first became dirty; after a failure, retry
  // kFlushRetryUs later (the error was printed), never in a tight loop.
  uint64_t flush_at_us = 0;
  bool flush_pending = false;
  for (;;) {
    if (g_camera != nullptr) g_camera->poll();
    {
      const vehicle::Outputs& o = core.vehicle().outputs();
      mux.poll({o.armed(), static_cast<uint32_t>(o.mode), o.armed() ? mavlink::kMavStateActive : mavlink::kMavStateStandby},
               clock.now_us());
    }
    if (can.ready()) node.poll(clock.now_us(), false);
    (void)core.run_once();
    watchdog.kick();
    const uint64_t now = clock.now_us();
    flight_log.tick(now);    // after the pass that ran the gyro chain
    if (can.ready()) node.publish_node_status_if_due(now);
    const bool armed = core.telemetry().vehicle.armed();
    led.set_pattern(g_status.imu_error ? stm32::LedPattern::kFault
                    : armed            ? stm32::LedPattern::kArmed
                                       : stm32::LedPattern::kDisarmed);
    led.update(now);
    // Flash writes stall the CPU for up to ~0.5 s: only while disarmed.
    if (storage.dirty() && !flush_pending) {
      flush_pending = true;
      flush_at_us = now + kFlushSettleUs;
    }
    if (flush_pending && !armed && now >= flush_at_us) {
      watchdog.kick();
      const auto r = storage.flush();
      g_status.flash_error = r ? nullptr : stm32::to_string(r.error());
      if (r) {
        flush_pending = false;
        print("params: saved to flash\r\n");
      } else {
        printf_line("params: %s (retrying in %u s)", g_status.flash_error,
                    static_cast<unsigned>(kFlushRetryUs / 1'000'000));
        flush_at_us = now + kFlushRetryUs;
      }
    }
  }
}
