// scheduler: a static, priority-ordered task table run against hal::Clock time, with a
// gyro-locked real-time chain and per-task statistics printed like Betaflight's `tasks`.
// Owns timing and statistics only; never allocates, blocks, or touches hardware. Not for ISRs.
//
// Model
// - The application declares a table of TaskDef (usually constexpr or static) and hands it to
//   init(); the scheduler copies it into fixed storage (at most kMaxTasks entries).
// - Tasks flagged `realtime_chain` form the gyro-locked chain (IMU read -> fusion -> rate
//   control -> mixer -> output). They all run at the loop rate (1 kHz default, up to 8 kHz),
//   always before any other task, in table order; their rate_hz and priority are ignored.
// - Other tasks run at their own rate_hz; when several are due the highest priority runs
//   first (ties: earliest due, then table order).
// - A "sliced" task (the network) is called with a time budget and returns true when its job
//   is finished; while it returns false it is resumed on every later pass, and its next job is
//   scheduled from the finished job's due time. run_until() calls it once per pass; a
//   background slice (run_once(), run_background_until()) calls it again and again while the
//   next call is expected to fit the window, so one selection and one clock read per call are
//   all the scheduler spends between calls.
// - Due times are exact: job n of a task is due at base + n * 1e6 / rate_hz (integer us), so
//   rates are honoured over any interval. A task that falls more than a period behind skips
//   the missed slots (counted as `missed`); it never runs twice to catch up. A sliced task set
//   back-to-back (set_back_to_back()) whose job ends past its next slot starts the next job at
//   once instead (due at that end; its slots re-anchor there).
//
// Time
// - run_until(now_us): lockstep use (SITL calls it once per IMU sample with the sample time).
//   Runs every task due at or before now_us, each at most once. Bounded: <= task_count() calls.
// - run_once(): board main loop. Reads the clock, runs the due chain (all of it, in order) or
//   else the single most urgent due task, deadline-aware when the chain is paced by the
//   schedule clock and that clock also measures: the task runs only if its expected duration
//   fits before the chain is next due (a sliced task: as many calls as fit). Returns whether
//   anything ran.
// - run_background_until(deadline): lockstep boards' idle time (HIL): tasks outside the chain,
//   most urgent first, while each next call is expected to end by `deadline` on the
//   measurement clock.
// - Expected duration: per task, the longest callback time of its last 2 x kExpectRuns calls
//   on the measurement clock (0 before the first). run_once()'s first background choice after
//   the chain runs even when it does not fit if it would not fit the whole window either. In
//   run_background_until() (whose window may start short) a task runs at a call's start after
//   16 calls it did not fit. Either way it is delayed, never starved.
//   Only run_once() and run_background_until() consult it: run_until() (SITL) never does, so
//   lockstep schedules do not depend on the host's timing.
// - Start time (for jitter) is read from the schedule clock just before each callback; execution
//   time is measured around the callback with the measurement clock (the schedule clock unless
//   set_measurement_clock() names another, e.g. a host monotonic clock under SITL lockstep).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::scheduler {

inline constexpr std::size_t kMaxTasks = 16;
inline constexpr std::size_t kMaxNameLength = 15;          // characters, excluding NUL
inline constexpr uint32_t kDefaultLoopRateHz = 1000;
inline constexpr uint32_t kMinLoopRateHz = 100;
inline constexpr uint32_t kMaxLoopRateHz = 8000;
inline constexpr uint64_t kUsPerSecond = 1'000'000;
// A start counts as "late" when it is more than this share of the task's period after its due time.
inline constexpr uint32_t kLatePercentOfPeriod = 10;
// A task's expected duration is its longest call in the last 2 x kExpectRuns calls.
inline constexpr uint32_t kExpectRuns = 64;
// Calls of a sliced task in one background slice, at most (bounds the loop; a window of 1 ms
// holds fewer calls of any real job).
inline constexpr uint32_t kMaxCallsPerSlice = 1024;
// Room for one formatted row of the task table (including NUL).
inline constexpr std::size_t kRowBufferSize = 112;

// Passed to every callback.
struct TaskTick {
  uint64_t now_us = 0;       // start time (schedule clock)
  uint64_t due_us = 0;       // when this job was due
  uint64_t dt_us = 0;        // since this task's previous start (0 on the first run)
  uint32_t budget_us = 0;    // the task's time budget (a sliced task must return within it)
};

using PeriodicFn = void (*)(void* ctx, const TaskTick& tick);
// Returns true when the job is finished, false to be resumed on the next scheduler call.
using SliceFn = bool (*)(void* ctx, const TaskTick& tick);

enum class TaskKind : uint8_t { kPeriodic, kSliced };

struct TaskDef {
  const char* name = nullptr;   // <= kMaxNameLength chars, unique
  uint32_t rate_hz = 0;         // jobs per second; ignored for chain tasks (loop rate)
  uint8_t priority = 0;         // higher runs first; ignored for chain tasks
  uint32_t budget_us = 0;       // execution longer than this counts as an overrun (> 0)
  TaskKind kind = TaskKind::kPeriodic;
  PeriodicFn periodic = nullptr;  // kind == kPeriodic
  SliceFn slice = nullptr;        // kind == kSliced
  void* ctx = nullptr;            // handed back to the callback
  bool realtime_chain = false;    // member of the gyro-locked chain (periodic only)
};

// Table helpers (constexpr, so tables can be static data).
constexpr TaskDef chain_task(const char* name, uint32_t budget_us, PeriodicFn fn, void* ctx) {
  TaskDef d;
  d.name = name;
  d.budget_us = budget_us;
  d.periodic = fn;
  d.ctx = ctx;
  d.realtime_chain = true;
  return d;
}
constexpr TaskDef periodic_task(const char* name, uint32_t rate_hz, uint8_t priority,
                                uint32_t budget_us, PeriodicFn fn, void* ctx) {
  TaskDef d;
  d.name = name;
  d.rate_hz = rate_hz;
  d.priority = priority;
  d.budget_us = budget_us;
  d.periodic = fn;
  d.ctx = ctx;
  return d;
}
constexpr TaskDef sliced_task(const char* name, uint32_t rate_hz, uint8_t priority,
                              uint32_t slice_budget_us, SliceFn fn, void* ctx) {
  TaskDef d;
  d.name = name;
  d.rate_hz = rate_hz;
  d.priority = priority;
  d.budget_us = slice_budget_us;
  d.kind = TaskKind::kSliced;
  d.slice = fn;
  d.ctx = ctx;
  return d;
}

// Bind a member function as a callback:  periodic_task("att", 500, 5, 100,
//     &member<Attitude, &Attitude::step>, &attitude)   where  void Attitude::step(const TaskTick&).
template <typename T, void (T::*Method)(const TaskTick&)>
void member(void* ctx, const TaskTick& tick) {
  (static_cast<T*>(ctx)->*Method)(tick);
}
template <typename T, bool (T::*Method)(const TaskTick&)>
bool member_slice(void* ctx, const TaskTick& tick) {
  return (static_cast<T*>(ctx)->*Method)(tick);
}

enum class Error : uint8_t {
  kTooManyTasks,
  kBadName,        // null, empty, too long or duplicate
  kNoCallback,     // callback missing for the task's kind
  kBadRate,        // rate_hz 0 or above the loop rate for a non-chain task
  kBadBudget,      // budget 0
  kSlicedInChain,  // a sliced task cannot be part of the real-time chain
  kBadLoopRate,    // outside [kMinLoopRateHz, kMaxLoopRateHz]
  kBadIndex,
};
const char* to_string(Error e);

// Per-task figures since init() or reset_stats().
struct TaskStats {
  SaturatingCounter runs;        // callback invocations (slices, for a sliced task)
  SaturatingCounter jobs;        // finished jobs (== runs for a periodic task)
  SaturatingCounter starts;      // jobs started (jitter is measured at each start)
  SaturatingCounter overruns;    // invocations longer than budget_us
  SaturatingCounter late;        // starts later than kLatePercentOfPeriod of the period
  SaturatingCounter missed;      // due slots skipped because the task fell behind
  uint64_t total_exec_us = 0;
  uint32_t max_exec_us = 0;
  uint32_t last_exec_us = 0;
  uint64_t total_jitter_us = 0;  // start minus due, summed over job starts
  uint32_t max_jitter_us = 0;

  uint32_t avg_exec_us() const {
    return runs.value == 0 ? 0 : static_cast<uint32_t>(total_exec_us / runs.value);
  }
  uint32_t avg_jitter_us() const {
    return starts.value == 0 ? 0 : static_cast<uint32_t>(total_jitter_us / starts.value);
  }
};

class Scheduler {
 public:
  explicit Scheduler(const hal::Clock& clock) : clock_(&clock), measure_(&clock) {}

  // Copies the table. Validates every entry; on error nothing is installed and the error names
  // the fault (failed_index() says which entry). Resets statistics and the time base.
  Status<Error> init(std::span<const TaskDef> tasks, uint32_t loop_rate_hz = kDefaultLoopRateHz);

  // Execution-time / load clock (nullptr: use the schedule clock). Must outlive the scheduler.
  void set_measurement_clock(const hal::Clock* clock) { measure_ = clock ? clock : clock_; }

  // Loop (chain) rate; takes effect from the chain's next due time.
  Status<Error> set_loop_rate_hz(uint32_t hz);
  uint32_t loop_rate_hz() const { return loop_rate_hz_; }
  // Rate of a non-chain task; takes effect from its next due time.
  Status<Error> set_rate_hz(std::size_t index, uint32_t hz);
  // A disabled task is never due; enabling it schedules it at the next call.
  Status<Error> set_enabled(std::size_t index, bool enabled);
  // Sliced tasks only: a job that ends past the next slot is followed at once by the next
  // (a network whose inference outlasts its period then runs back to back, not every other
  // slot). Off by default.
  Status<Error> set_back_to_back(std::size_t index, bool on);

  // Gyro-locked chain: when on, the chain is due once per notify_gyro_sample() (its jitter is
  // measured from the sample time) instead of on its own loop-rate clock. Use it when the IMU
  // data-ready interrupt or the SITL RawIMU frame paces the loop and sample times wander.
  // Switching back to clock pacing makes the chain due at the next call (no catch-up).
  void set_chain_locked_to_samples(bool locked);
  // Record a new gyro sample (safe to call from the thread that calls run_*; not an ISR API).
  // Samples not consumed by the chain before the next one count as `missed`.
  void notify_gyro_sample(uint64_t sample_us);

  // Lockstep: run everything due at or before now_us (each task at most once). Returns calls made.
  std::size_t run_until(uint64_t now_us);
  // Main loop: run the due chain, or else the most urgent due task if it fits before the
  // chain is next due (see Time above). Returns whether one ran.
  bool run_once();
  // Lockstep idle time: background tasks while their next call is expected to end by
  // deadline_us (measurement clock). Returns callback calls made.
  std::size_t run_background_until(uint64_t deadline_us);
  // Expected duration of the task's next call (measurement clock, us; 0 before its first).
  uint32_t expected_us(std::size_t index) const;

  void reset_stats();

  std::size_t task_count() const { return count_; }
  std::size_t failed_index() const { return failed_index_; }
  const TaskDef& task(std::size_t index) const;
  const TaskStats& stats(std::size_t index) const;
  uint32_t rate_hz(std::size_t index) const;          // effective rate (loop rate for chain)
  bool enabled(std::size_t index) const;
  // Index of the task with this name, or task_count() when absent.
  std::size_t find(std::string_view name) const;

  // Callback time (measurement clock) per schedule time since the first run, in 0.1 % units
  // (1000 = 100 %). Under lockstep (SITL, HIL) the schedule clock is the simulation's, so this
  // is the share of a real-time core the tasks need, whatever the host or the emulator spends
  // waiting between steps.
  uint32_t task_load_permille(std::size_t index) const;
  uint32_t total_load_permille() const;
  // Measured job rate (finished jobs per second of schedule time since the first run).
  uint32_t measured_rate_hz(std::size_t index) const;
  uint64_t elapsed_us() const;        // schedule time since the first run

  // Task table text: row 0 is the header, rows 1..task_count() the tasks, the last row the
  // total. Each row is one line without line ending; writes a NUL-terminated string and returns
  // its length (0 for a row past the end). Rows are < kRowBufferSize characters.
  std::size_t table_rows() const { return count_ + 2; }
  std::size_t format_row(std::size_t row, std::span<char> out) const;
  // Writes the whole table to a console, rows ending in "\r\n".
  void format_tasks(hal::Console& out) const;

 private:
  struct Slot {
    TaskDef def;
    TaskStats stats;
    uint32_t rate_hz = 0;
    uint64_t base_us = 0;     // due(n) = base_us + n * 1e6 / rate_hz
    uint64_t n = 0;
    uint64_t last_start_us = 0;
    bool has_run = false;
    bool enabled = true;
    bool in_progress = false; // sliced job started but not finished
    bool ran_this_pass = false;
    bool rebase = false;      // re-anchor base_us at the next call (after enable)
    bool back_to_back = false;  // sliced: a late-ending job is followed at once
    uint32_t sample_seq_seen = 0;  // chain, locked mode: last gyro sample consumed
    uint64_t next_due_us = 0;  // base_us + n * 1e6 / rate_hz, kept by set_due()
    uint64_t period_us = 0;    // 1e6 / rate_hz
    uint32_t expect_max[2] = {0, 0};  // longest call: this bucket of kExpectRuns, the last
    uint32_t expect_runs = 0;         // calls in this bucket
    uint32_t deferrals = 0;           // run_background_until() windows it did not fit
  };

  uint64_t due_us(const Slot& s) const;
  bool is_due(const Slot& s, uint64_t now_us) const;
  void start_if_needed(uint64_t now_us);
  void begin_pass(uint64_t now_us);
  std::size_t pick(uint64_t now_us, bool chain_only) const;
  // Runs the task: one call, or for a sliced task (when deadline_us is given) calls while the
  // next one is expected to end by it (measurement clock). Returns calls made.
  std::size_t execute(Slot& s, uint64_t now_us, const uint64_t* deadline_us = nullptr);
  void advance(Slot& s, uint64_t now_us);
  void set_due(Slot& s);  // after base_us, n or rate_hz changed
  static uint32_t expected(const Slot& s) {
    return s.expect_max[0] > s.expect_max[1] ? s.expect_max[0] : s.expect_max[1];
  }
  static void note_call(Slot& s, uint32_t exec_us);
  // A background task may start: it is expected to end by deadline_us, or it is forced.
  bool may_start(const Slot& s, uint64_t now_us, uint64_t deadline_us, bool forced) const;
  bool deadline_paced() const;
  uint64_t chain_due_us() const;

  const hal::Clock* clock_;
  const hal::Clock* measure_;
  Slot slots_[kMaxTasks]{};
  std::size_t count_ = 0;
  std::size_t failed_index_ = 0;
  uint32_t loop_rate_hz_ = kDefaultLoopRateHz;
  bool started_ = false;
  uint64_t start_us_ = 0;
  uint64_t last_now_us_ = 0;
  bool chain_locked_ = false;
  uint32_t sample_seq_ = 0;
  uint64_t sample_us_ = 0;
  bool window_start_ = false;  // the chain ran and no background task since
  uint64_t chain_end_us_ = 0;  // when the chain last finished (run_once)
};
}  // namespace canopy::scheduler
