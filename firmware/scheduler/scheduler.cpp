#include "firmware/scheduler/scheduler.hpp"

#include <cstdio>
#include <cstring>

namespace canopy::scheduler {
namespace {

constexpr uint32_t kPercent = 100;
constexpr uint32_t kPermille = 1000;
constexpr uint64_t kUsPerMs = 1000;
constexpr std::size_t kNone = kMaxTasks;
// run_background_until(): a task that did not fit this many windows runs at the next one's start.
constexpr uint32_t kMaxDeferrals = 16;

std::size_t bounded_strlen(const char* s, std::size_t limit) {
  std::size_t n = 0;
  while (n <= limit && s[n] != '\0') ++n;
  return n;
}

uint32_t clamp_u32(uint64_t v) { return v > UINT32_MAX ? UINT32_MAX : static_cast<uint32_t>(v); }

// snprintf into a span; returns the length written (truncated output is still NUL-terminated).
template <typename... Args>
std::size_t format_into(std::span<char> out, const char* fmt, Args... args) {
  if (out.empty()) return 0;
  const int n = std::snprintf(out.data(), out.size(), fmt, args...);
  if (n < 0) {
    out[0] = '\0';
    return 0;
  }
  const auto len = static_cast<std::size_t>(n);
  return len < out.size() ? len : out.size() - 1;
}

}  // namespace

const char* to_string(Error e) {
  switch (e) {
    case Error::kTooManyTasks: return "too many tasks";
    case Error::kBadName: return "task name missing, too long or duplicate";
    case Error::kNoCallback: return "task callback missing";
    case Error::kBadRate: return "task rate out of range";
    case Error::kBadBudget: return "task time budget is zero";
    case Error::kSlicedInChain: return "sliced task cannot be in the real-time chain";
    case Error::kBadLoopRate: return "loop rate out of range";
    case Error::kBadIndex: return "no such task";
  }
  return "unknown scheduler error";
}

Status<Error> Scheduler::init(std::span<const TaskDef> tasks, uint32_t loop_rate_hz) {
  if (loop_rate_hz < kMinLoopRateHz || loop_rate_hz > kMaxLoopRateHz) {
    failed_index_ = 0;
    return unexpected(Error::kBadLoopRate);
  }
  if (tasks.size() > kMaxTasks) {
    failed_index_ = kMaxTasks;
    return unexpected(Error::kTooManyTasks);
  }
  for (std::size_t i = 0; i < tasks.size(); ++i) {
    const TaskDef& d = tasks[i];
    failed_index_ = i;
    if (d.name == nullptr) return unexpected(Error::kBadName);
    const std::size_t len = bounded_strlen(d.name, kMaxNameLength);
    if (len == 0 || len > kMaxNameLength) return unexpected(Error::kBadName);
    for (std::size_t j = 0; j < i; ++j) {
      if (std::strcmp(tasks[j].name, d.name) == 0) return unexpected(Error::kBadName);
    }
    if (d.kind == TaskKind::kPeriodic && d.periodic == nullptr) return unexpected(Error::kNoCallback);
    if (d.kind == TaskKind::kSliced && d.slice == nullptr) return unexpected(Error::kNoCallback);
    if (d.realtime_chain && d.kind == TaskKind::kSliced) return unexpected(Error::kSlicedInChain);
    if (!d.realtime_chain && (d.rate_hz == 0 || d.rate_hz > kMaxLoopRateHz)) {
      return unexpected(Error::kBadRate);
    }
    if (d.budget_us == 0) return unexpected(Error::kBadBudget);
  }
  loop_rate_hz_ = loop_rate_hz;
  count_ = tasks.size();
  for (std::size_t i = 0; i < count_; ++i) {
    slots_[i] = Slot{};
    slots_[i].def = tasks[i];
    slots_[i].rate_hz = tasks[i].realtime_chain ? loop_rate_hz : tasks[i].rate_hz;
    set_due(slots_[i]);
  }
  started_ = false;
  window_start_ = false;
  sample_seq_ = 0;
  sample_us_ = 0;
  return {};
}

Status<Error> Scheduler::set_loop_rate_hz(uint32_t hz) {
  if (hz < kMinLoopRateHz || hz > kMaxLoopRateHz) return unexpected(Error::kBadLoopRate);
  loop_rate_hz_ = hz;
  for (std::size_t i = 0; i < count_; ++i) {
    Slot& s = slots_[i];
    if (!s.def.realtime_chain) continue;
    if (started_) {
      s.base_us = due_us(s);
      s.n = 0;
    }
    s.rate_hz = hz;
    set_due(s);
  }
  return {};
}

Status<Error> Scheduler::set_rate_hz(std::size_t index, uint32_t hz) {
  if (index >= count_ || slots_[index].def.realtime_chain) return unexpected(Error::kBadIndex);
  if (hz == 0 || hz > kMaxLoopRateHz) return unexpected(Error::kBadRate);
  Slot& s = slots_[index];
  if (started_) {
    s.base_us = due_us(s);
    s.n = 0;
  }
  s.rate_hz = hz;
  set_due(s);
  return {};
}

Status<Error> Scheduler::set_enabled(std::size_t index, bool on) {
  if (index >= count_) return unexpected(Error::kBadIndex);
  Slot& s = slots_[index];
  if (on && !s.enabled) {
    s.rebase = true;  // due at the next call
    s.in_progress = false;
    s.sample_seq_seen = sample_seq_;
  }
  s.enabled = on;
  return {};
}

Status<Error> Scheduler::set_back_to_back(std::size_t index, bool on) {
  if (index >= count_ || slots_[index].def.kind != TaskKind::kSliced) return unexpected(Error::kBadIndex);
  slots_[index].back_to_back = on;
  return {};
}

void Scheduler::set_chain_locked_to_samples(bool locked) {
  if (chain_locked_ && !locked) {
    for (std::size_t i = 0; i < count_; ++i) {
      if (slots_[i].def.realtime_chain) slots_[i].rebase = true;
    }
  }
  if (!chain_locked_ && locked) {
    for (std::size_t i = 0; i < count_; ++i) slots_[i].sample_seq_seen = sample_seq_;
  }
  chain_locked_ = locked;
}

void Scheduler::notify_gyro_sample(uint64_t sample_us) {
  ++sample_seq_;
  sample_us_ = sample_us;
}

uint64_t Scheduler::due_us(const Slot& s) const {
  if (s.def.realtime_chain && chain_locked_) return sample_us_;
  return s.next_due_us;
}

void Scheduler::set_due(Slot& s) {
  s.next_due_us = s.base_us + s.n * kUsPerSecond / s.rate_hz;
  s.period_us = kUsPerSecond / s.rate_hz;
}

void Scheduler::note_call(Slot& s, uint32_t exec_us) {
  if (exec_us > s.expect_max[0]) s.expect_max[0] = exec_us;
  if (++s.expect_runs >= kExpectRuns) {
    s.expect_max[1] = s.expect_max[0];
    s.expect_max[0] = 0;
    s.expect_runs = 0;
  }
}

bool Scheduler::deadline_paced() const { return !chain_locked_ && measure_ == clock_; }

uint64_t Scheduler::chain_due_us() const {
  uint64_t due = UINT64_MAX;
  for (std::size_t i = 0; i < count_; ++i) {
    const Slot& s = slots_[i];
    if (s.def.realtime_chain && s.enabled && s.next_due_us < due) due = s.next_due_us;
  }
  return due;
}

bool Scheduler::may_start(const Slot& s, uint64_t now_us, uint64_t deadline_us, bool forced) const {
  return forced || now_us + expected(s) <= deadline_us;
}

uint32_t Scheduler::expected_us(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  return expected(slots_[index]);
}

bool Scheduler::is_due(const Slot& s, uint64_t now_us) const {
  if (!s.enabled || s.ran_this_pass) return false;
  if (s.def.realtime_chain && chain_locked_) return s.sample_seq_seen != sample_seq_;
  return s.in_progress || due_us(s) <= now_us;
}

void Scheduler::start_if_needed(uint64_t now_us) {
  if (started_) return;
  started_ = true;
  start_us_ = now_us;
  last_now_us_ = now_us;
  for (std::size_t i = 0; i < count_; ++i) {
    slots_[i].base_us = now_us;
    slots_[i].n = 0;
    set_due(slots_[i]);
  }
}

std::size_t Scheduler::pick(uint64_t now_us, bool chain_only) const {
  // The chain first, in table order.
  for (std::size_t i = 0; i < count_; ++i) {
    if (slots_[i].def.realtime_chain && is_due(slots_[i], now_us)) return i;
  }
  if (chain_only) return kNone;
  std::size_t best = kNone;
  for (std::size_t i = 0; i < count_; ++i) {
    const Slot& s = slots_[i];
    if (s.def.realtime_chain || !is_due(s, now_us)) continue;
    if (best == kNone) {
      best = i;
      continue;
    }
    const Slot& b = slots_[best];
    if (s.def.priority > b.def.priority ||
        (s.def.priority == b.def.priority && due_us(s) < due_us(b))) {
      best = i;
    }
  }
  return best;
}

std::size_t Scheduler::execute(Slot& s, uint64_t now_us, const uint64_t* deadline_us) {
  const uint64_t start = clock_->now_us();
  TaskTick tick;
  tick.now_us = start;
  tick.due_us = due_us(s);
  tick.dt_us = (s.has_run && start > s.last_start_us) ? start - s.last_start_us : 0;
  tick.budget_us = s.def.budget_us;

  TaskStats& st = s.stats;
  if (!s.in_progress) {
    const uint64_t jitter = start > tick.due_us ? start - tick.due_us : 0;
    st.starts.bump();
    st.total_jitter_us += jitter;
    if (jitter > st.max_jitter_us) st.max_jitter_us = clamp_u32(jitter);
    if (jitter * kPercent > s.period_us * kLatePercentOfPeriod) st.late.bump();
    if (s.def.realtime_chain && chain_locked_ && sample_seq_ - s.sample_seq_seen > 1) {
      for (uint32_t k = 1; k < sample_seq_ - s.sample_seq_seen; ++k) st.missed.bump();
    }
  }

  bool finished = true;
  std::size_t calls = 0;
  uint64_t m0 = measure_->now_us();
  do {  // one call, or (sliced, with a deadline) calls while the next is expected to fit
    if (s.def.kind == TaskKind::kSliced) {
      finished = s.def.slice(s.def.ctx, tick);
    } else {
      s.def.periodic(s.def.ctx, tick);
    }
    const uint64_t m1 = measure_->now_us();
    const uint32_t exec = clamp_u32(m1 > m0 ? m1 - m0 : 0);
    ++calls;
    st.runs.bump();
    st.total_exec_us += exec;
    st.last_exec_us = exec;
    if (exec > st.max_exec_us) st.max_exec_us = exec;
    if (exec > s.def.budget_us) st.overruns.bump();
    note_call(s, exec);
    m0 = m1;
  } while (!finished && deadline_us != nullptr && calls < kMaxCallsPerSlice &&
           may_start(s, m0, *deadline_us, false));

  s.last_start_us = start;
  s.has_run = true;
  s.ran_this_pass = true;
  if (finished) {
    st.jobs.bump();
    s.in_progress = false;
    advance(s, now_us);
  } else {
    s.in_progress = true;
  }
  return calls;
}

void Scheduler::advance(Slot& s, uint64_t now_us) {
  if (s.def.realtime_chain && chain_locked_) {
    s.sample_seq_seen = sample_seq_;
    return;
  }
  ++s.n;
  set_due(s);
  if (due_us(s) > now_us) return;
  // Fell behind by more than a period: skip to the first slot after now (never catch up).
  // Smallest k with floor(k * 1e6 / rate) > now - base  is  ceil((now - base + 1) * rate / 1e6).
  const uint64_t elapsed = now_us - s.base_us;
  const uint64_t k = ((elapsed + 1) * s.rate_hz + kUsPerSecond - 1) / kUsPerSecond;
  for (uint64_t m = s.n; m < k; ++m) s.stats.missed.bump();
  if (s.back_to_back) {  // the next job now, its slots from here
    s.base_us = now_us;
    s.n = 0;
  } else {
    s.n = k;
  }
  set_due(s);
}

void Scheduler::begin_pass(uint64_t now_us) {
  start_if_needed(now_us);
  if (now_us > last_now_us_) last_now_us_ = now_us;
  for (std::size_t i = 0; i < count_; ++i) {
    Slot& s = slots_[i];
    s.ran_this_pass = false;
    if (s.rebase) {
      s.rebase = false;
      s.base_us = now_us;
      s.n = 0;
      set_due(s);
    }
  }
}

std::size_t Scheduler::run_until(uint64_t now_us) {
  begin_pass(now_us);
  std::size_t calls = 0;
  for (std::size_t iter = 0; iter < count_; ++iter) {  // each task runs at most once
    const std::size_t idx = pick(now_us, false);
    if (idx == kNone) break;
    execute(slots_[idx], now_us);
    ++calls;
  }
  return calls;
}

bool Scheduler::run_once() {
  const uint64_t now_us = clock_->now_us();
  begin_pass(now_us);
  const std::size_t first = pick(now_us, false);
  if (first == kNone) return false;
  Slot& s = slots_[first];
  if (s.def.realtime_chain) {
    execute(s, now_us);
    for (std::size_t iter = 0; iter < count_; ++iter) {  // the rest of the chain, in order
      const std::size_t idx = pick(now_us, true);
      if (idx == kNone) break;
      execute(slots_[idx], now_us);
    }
    window_start_ = true;
    chain_end_us_ = clock_->now_us();
    return true;
  }
  if (!deadline_paced()) {  // no chain due time on the measuring clock: one call, as it comes
    execute(s, now_us);
    return true;
  }
  const uint64_t deadline = chain_due_us();
  // The first choice after the chain runs even if it does not fit: it never would.
  const bool never_fits = window_start_ && chain_end_us_ + expected(s) > deadline;
  if (!may_start(s, now_us, deadline, never_fits)) return false;
  window_start_ = false;
  execute(s, now_us, &deadline);
  return true;
}

std::size_t Scheduler::run_background_until(uint64_t deadline_us) {
  const uint64_t now_us = clock_->now_us();
  begin_pass(now_us);
  std::size_t calls = 0;
  for (std::size_t iter = 0; iter < count_; ++iter) {  // each task at most once
    const std::size_t idx = pick(now_us, false);
    if (idx == kNone || slots_[idx].def.realtime_chain) break;
    Slot& s = slots_[idx];
    // The window's first choice runs after kMaxDeferrals windows that it did not fit.
    const bool forced = iter == 0 && s.deferrals >= kMaxDeferrals;
    if (!may_start(s, measure_->now_us(), deadline_us, forced)) {
      if (iter == 0) ++s.deferrals;
      break;
    }
    s.deferrals = 0;
    calls += execute(s, now_us, &deadline_us);
  }
  return calls;
}

void Scheduler::reset_stats() {
  for (std::size_t i = 0; i < count_; ++i) slots_[i].stats = TaskStats{};
  if (started_) start_us_ = last_now_us_;
}

const TaskDef& Scheduler::task(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  return slots_[index].def;
}

const TaskStats& Scheduler::stats(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  return slots_[index].stats;
}

uint32_t Scheduler::rate_hz(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  return slots_[index].rate_hz;
}

bool Scheduler::enabled(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  return slots_[index].enabled;
}

std::size_t Scheduler::find(std::string_view name) const {
  for (std::size_t i = 0; i < count_; ++i) {
    if (name == slots_[i].def.name) return i;
  }
  return count_;
}

uint64_t Scheduler::elapsed_us() const { return started_ ? last_now_us_ - start_us_ : 0; }

uint32_t Scheduler::task_load_permille(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  const uint64_t elapsed = elapsed_us();
  if (elapsed == 0) return 0;
  return clamp_u32(slots_[index].stats.total_exec_us * kPermille / elapsed);
}

uint32_t Scheduler::total_load_permille() const {
  const uint64_t elapsed = elapsed_us();
  if (elapsed == 0) return 0;
  uint64_t total = 0;
  for (std::size_t i = 0; i < count_; ++i) total += slots_[i].stats.total_exec_us;
  return clamp_u32(total * kPermille / elapsed);
}

uint32_t Scheduler::measured_rate_hz(std::size_t index) const {
  CANOPY_ASSERT(index < count_);
  const uint64_t elapsed = elapsed_us();
  if (elapsed == 0) return 0;
  return clamp_u32(static_cast<uint64_t>(slots_[index].stats.jobs.value) * kUsPerSecond / elapsed);
}

std::size_t Scheduler::format_row(std::size_t row, std::span<char> out) const {
  if (out.empty()) return 0;
  out[0] = '\0';
  if (row == 0) {
    return format_into(out, "%-2s %-15s %7s %7s %7s %7s %7s %6s %7s %9s", "id", "task", "rate/hz",
                       "real/hz", "max/us", "avg/us", "load%", "late", "overrun", "runs");
  }
  if (row <= count_) {
    const std::size_t i = row - 1;
    const Slot& s = slots_[i];
    const uint32_t load = task_load_permille(i);
    return format_into(out, "%02u %-15s %7lu %7lu %7lu %7lu %5lu.%1lu %6lu %7lu %9lu%s",
                       static_cast<unsigned>(i), s.def.name, static_cast<unsigned long>(s.rate_hz),
                       static_cast<unsigned long>(measured_rate_hz(i)),
                       static_cast<unsigned long>(s.stats.max_exec_us),
                       static_cast<unsigned long>(s.stats.avg_exec_us()),
                       static_cast<unsigned long>(load / 10), static_cast<unsigned long>(load % 10),
                       static_cast<unsigned long>(s.stats.late.value),
                       static_cast<unsigned long>(s.stats.overruns.value),
                       static_cast<unsigned long>(s.stats.runs.value),
                       s.enabled ? "" : " (off)");
  }
  if (row == count_ + 1) {
    const uint32_t load = total_load_permille();
    return format_into(out, "Total CPU load %lu.%1lu%% over %lu ms, loop %lu Hz%s",
                       static_cast<unsigned long>(load / 10), static_cast<unsigned long>(load % 10),
                       static_cast<unsigned long>(elapsed_us() / kUsPerMs),
                       static_cast<unsigned long>(loop_rate_hz_),
                       chain_locked_ ? " (gyro-locked)" : "");
  }
  return 0;
}

void Scheduler::format_tasks(hal::Console& out) const {
  char line[kRowBufferSize];
  static constexpr char kEol[] = "\r\n";
  for (std::size_t row = 0; row < table_rows(); ++row) {
    const std::size_t n = format_row(row, line);
    out.write(std::span<const char>(line, n));
    out.write(std::span<const char>(kEol, 2));
  }
}

}  // namespace canopy::scheduler
