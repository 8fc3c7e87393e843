#include "firmware/scheduler/scheduler.hpp"

#include <gtest/gtest.h>

#include <array>
#include <string>
#include <vector>

namespace {
using namespace canopy::scheduler;

struct FakeClock final : canopy::hal::Clock {
  uint64_t t = 0;
  uint64_t now_us() const override { return t; }
};

// A callback context that counts calls and can burn simulated time inside the callback.
struct Probe {
  FakeClock* clock = nullptr;
  uint32_t calls = 0;
  uint32_t burn_us = 0;          // advance the clock this much per call
  std::vector<std::string>* log = nullptr;
  const char* tag = "";
  TaskTick last{};
};

void probe_fn(void* ctx, const TaskTick& tick) {
  auto* p = static_cast<Probe*>(ctx);
  ++p->calls;
  p->last = tick;
  if (p->log) p->log->push_back(p->tag);
  if (p->clock) p->clock->t += p->burn_us;
}

// Drive the scheduler like SITL lockstep: set the clock to each sample time, then run_until.
void lockstep(FakeClock& clock, Scheduler& s, uint64_t from_us, uint64_t to_us, uint64_t step_us) {
  for (uint64_t t = from_us; t < to_us; t += step_us) {
    if (clock.t < t) clock.t = t;
    s.run_until(t);
  }
}

TEST(Scheduler, RatesHonouredOverOneSimulatedSecond) {
  FakeClock clock;
  Probe chain, att, pos, telem, odd;
  const std::array tasks{
      chain_task("rate_chain", 200, probe_fn, &chain),
      periodic_task("attitude", 500, 50, 100, probe_fn, &att),
      periodic_task("position", 100, 40, 200, probe_fn, &pos),
      periodic_task("telemetry", 50, 20, 300, probe_fn, &telem),
      periodic_task("odd_rate", 3, 10, 300, probe_fn, &odd),
  };
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  lockstep(clock, s, 0, 1'000'000, 1000);
  EXPECT_EQ(chain.calls, 1000u);
  EXPECT_EQ(att.calls, 500u);
  EXPECT_EQ(pos.calls, 100u);
  EXPECT_EQ(telem.calls, 50u);
  EXPECT_EQ(odd.calls, 3u);  // due at 0, 333333, 666666 exactly
  EXPECT_EQ(s.stats(0).missed.value, 0u);
  EXPECT_EQ(s.stats(1).runs.value, 500u);
}

TEST(Scheduler, LoopRateConfigurableUpTo8kHz) {
  FakeClock clock;
  Probe chain, att;
  const std::array tasks{chain_task("gyro", 20, probe_fn, &chain),
                         periodic_task("attitude", 500, 50, 100, probe_fn, &att)};
  Scheduler s(clock);
  EXPECT_EQ(s.init(tasks, 9000).error(), Error::kBadLoopRate);
  EXPECT_EQ(s.init(tasks, 50).error(), Error::kBadLoopRate);
  ASSERT_TRUE(s.init(tasks, 8000));
  EXPECT_EQ(s.rate_hz(0), 8000u);
  lockstep(clock, s, 0, 1'000'000, 125);
  EXPECT_EQ(chain.calls, 8000u);
  EXPECT_EQ(att.calls, 500u);
}

TEST(Scheduler, ChangingLoopRateTakesEffect) {
  FakeClock clock;
  Probe chain;
  const std::array tasks{chain_task("gyro", 20, probe_fn, &chain)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  lockstep(clock, s, 0, 100'000, 250);  // 1 kHz loop stepped at 4 kHz: 100 runs
  EXPECT_EQ(chain.calls, 100u);
  ASSERT_TRUE(s.set_loop_rate_hz(4000));
  lockstep(clock, s, 100'000, 200'000, 250);
  EXPECT_EQ(chain.calls, 500u);
  EXPECT_FALSE(s.set_loop_rate_hz(16000));
}

TEST(Scheduler, ChainFirstThenHigherPriorityWhenSeveralDue) {
  FakeClock clock;
  std::vector<std::string> log;
  Probe imu{nullptr, 0, 0, &log, "imu"}, mixer{nullptr, 0, 0, &log, "mixer"};
  Probe low{nullptr, 0, 0, &log, "low"}, high{nullptr, 0, 0, &log, "high"};
  Probe mid{nullptr, 0, 0, &log, "mid"};
  const std::array tasks{
      periodic_task("low", 100, 1, 100, probe_fn, &low),
      chain_task("imu", 50, probe_fn, &imu),
      periodic_task("high", 100, 9, 100, probe_fn, &high),
      chain_task("mixer", 50, probe_fn, &mixer),
      periodic_task("mid", 100, 5, 100, probe_fn, &mid),
  };
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  EXPECT_EQ(s.run_until(0), 5u);
  const std::vector<std::string> expected{"imu", "mixer", "high", "mid", "low"};
  EXPECT_EQ(log, expected);
}

TEST(Scheduler, EqualPriorityRunsEarliestDueFirst) {
  FakeClock clock;
  std::vector<std::string> log;
  Probe a{nullptr, 0, 0, &log, "a"}, b{nullptr, 0, 0, &log, "b"};
  const std::array tasks{periodic_task("a", 100, 5, 100, probe_fn, &a),
                         periodic_task("b", 400, 5, 100, probe_fn, &b)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  s.run_until(0);  // both run; next due: a at 10000, b at 2500
  log.clear();
  s.run_until(12'000);  // both due: b (due 2500) before a (due 10000) despite table order
  EXPECT_EQ(log, (std::vector<std::string>{"b", "a"}));
}

TEST(Scheduler, OverrunCountedWhenExecutionExceedsBudget) {
  FakeClock clock;
  Probe slow{&clock, 0, 300}, fast{&clock, 0, 50};
  const std::array tasks{periodic_task("slow", 100, 5, 200, probe_fn, &slow),
                         periodic_task("fast", 100, 4, 200, probe_fn, &fast)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  lockstep(clock, s, 0, 100'000, 1000);
  EXPECT_EQ(s.stats(0).runs.value, 10u);
  EXPECT_EQ(s.stats(0).overruns.value, 10u);
  EXPECT_EQ(s.stats(0).max_exec_us, 300u);
  EXPECT_EQ(s.stats(0).avg_exec_us(), 300u);
  EXPECT_EQ(s.stats(1).overruns.value, 0u);
  EXPECT_EQ(s.stats(1).max_exec_us, 50u);
}

TEST(Scheduler, StartJitterMeasuredAndLateCounted) {
  FakeClock clock;
  Probe hog{&clock, 0, 150}, victim{&clock, 0, 0}, patient{&clock, 0, 0};
  const std::array tasks{chain_task("hog", 500, probe_fn, &hog),
                         periodic_task("victim", 1000, 5, 100, probe_fn, &victim),
                         periodic_task("patient", 100, 1, 100, probe_fn, &patient)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  lockstep(clock, s, 0, 10'000, 1000);
  // victim starts 150 us after its due time every tick: 15 % of a 1 ms period -> late.
  EXPECT_EQ(s.stats(1).max_jitter_us, 150u);
  EXPECT_EQ(s.stats(1).avg_jitter_us(), 150u);
  EXPECT_EQ(s.stats(1).late.value, 10u);
  EXPECT_EQ(victim.last.now_us - victim.last.due_us, 150u);
  // patient is also 150 us late but that is 1.5 % of its 10 ms period: not late.
  EXPECT_EQ(s.stats(2).max_jitter_us, 150u);
  EXPECT_EQ(s.stats(2).late.value, 0u);
  EXPECT_EQ(s.stats(0).max_jitter_us, 0u);
}

TEST(Scheduler, FallingBehindSkipsSlotsInsteadOfCatchingUp) {
  FakeClock clock;
  Probe p;
  const std::array tasks{periodic_task("p", 1000, 5, 100, probe_fn, &p)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  s.run_until(0);
  clock.t = 10'500;
  EXPECT_EQ(s.run_until(10'500), 1u);
  EXPECT_EQ(p.calls, 2u);
  EXPECT_EQ(s.stats(0).missed.value, 9u);  // slots 2000..10000 skipped (1000 ran late)
  EXPECT_EQ(s.stats(0).max_jitter_us, 9500u);
  clock.t = 11'000;
  EXPECT_EQ(s.run_until(11'000), 1u);      // back on the original phase
  EXPECT_EQ(p.last.due_us, 11'000u);
}

struct Network {
  uint32_t slices = 0;
  uint32_t jobs_done = 0;
  uint32_t slices_per_job = 3;
  uint32_t progress = 0;
  uint32_t seen_budget = 0;
  uint64_t first_due = 0;
  bool step(const TaskTick& tick) {
    ++slices;
    seen_budget = tick.budget_us;
    if (progress == 0) first_due = tick.due_us;
    if (++progress < slices_per_job) return false;
    progress = 0;
    ++jobs_done;
    return true;
  }
};

TEST(Scheduler, SlicedNetworkTaskResumesUntilFinished) {
  FakeClock clock;
  Network net;
  Probe chain;
  const std::array tasks{
      chain_task("gyro", 100, probe_fn, &chain),
      sliced_task("network", 10, 1, 400, &member_slice<Network, &Network::step>, &net)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  lockstep(clock, s, 0, 3000, 1000);  // one slice per call: job 1 finishes on the 3rd call
  EXPECT_EQ(net.slices, 3u);
  EXPECT_EQ(net.jobs_done, 1u);
  EXPECT_EQ(net.seen_budget, 400u);
  EXPECT_EQ(s.stats(1).runs.value, 3u);
  EXPECT_EQ(s.stats(1).jobs.value, 1u);
  EXPECT_EQ(s.stats(1).starts.value, 1u);
  lockstep(clock, s, 3000, 100'000, 1000);  // idle until the next job is due at 100 ms
  EXPECT_EQ(net.slices, 3u);
  lockstep(clock, s, 100'000, 1'000'000, 1000);
  EXPECT_EQ(net.jobs_done, 10u);  // 10 Hz honoured: due from the job's due time, not its end
  EXPECT_EQ(net.first_due, 900'000u);
  EXPECT_EQ(chain.calls, 1000u);  // the chain never waited for the network
}

TEST(Scheduler, SliceExceedingItsBudgetIsAnOverrun) {
  FakeClock clock;
  struct Greedy {
    FakeClock* c;
    bool step(const TaskTick& tick) {
      c->t += tick.budget_us + 1;
      return true;
    }
  } greedy{&clock};
  const std::array tasks{sliced_task("net", 10, 1, 400, &member_slice<Greedy, &Greedy::step>, &greedy)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  s.run_until(0);
  EXPECT_EQ(s.stats(0).overruns.value, 1u);
  EXPECT_EQ(s.stats(0).max_exec_us, 401u);
}

TEST(Scheduler, CpuLoadIsExecutionShareOfElapsedTime) {
  FakeClock clock;
  Probe chain{&clock, 0, 100}, att{&clock, 0, 50};
  const std::array tasks{chain_task("gyro", 200, probe_fn, &chain),
                         periodic_task("attitude", 500, 5, 100, probe_fn, &att)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  lockstep(clock, s, 0, 1'000'001, 1000);  // ends right after a tick at t = 1 s
  // chain: 1001 x 100 us, attitude: 501 x 50 us over ~1.00015 s.
  EXPECT_NEAR(s.task_load_permille(0), 100u, 1u);
  EXPECT_NEAR(s.task_load_permille(1), 25u, 1u);
  EXPECT_NEAR(s.total_load_permille(), 125u, 1u);
  s.reset_stats();
  EXPECT_EQ(s.stats(0).runs.value, 0u);
  EXPECT_EQ(s.total_load_permille(), 0u);
}

TEST(Scheduler, SeparateMeasurementClockTimesCallbacks) {
  FakeClock sim, wall;
  Probe chain{&wall, 0, 40};  // sim time stands still inside callbacks; the wall clock moves
  const std::array tasks{chain_task("gyro", 30, probe_fn, &chain)};
  Scheduler s(sim);
  ASSERT_TRUE(s.init(tasks));
  s.set_measurement_clock(&wall);
  lockstep(sim, s, 0, 10'000, 1000);
  EXPECT_EQ(s.stats(0).max_exec_us, 40u);
  EXPECT_EQ(s.stats(0).overruns.value, 10u);
  EXPECT_EQ(s.stats(0).max_jitter_us, 0u);  // starts measured on the schedule clock
}

TEST(Scheduler, LoadIsCallbackTimePerScheduleTimeWhenTheMeasurementClockRunsOnBetweenSteps) {
  // HIL/SITL lockstep: the measurement clock (the board's SysTick, the host's CPU clock) also
  // runs while the board waits for the next step; the load must not count that wait.
  FakeClock sim, board;
  Probe chain{&board, 0, 100};  // 100 us a callback on the board's clock
  const std::array tasks{chain_task("gyro", 1000, probe_fn, &chain)};
  Scheduler s(sim);
  ASSERT_TRUE(s.init(tasks));
  s.set_measurement_clock(&board);
  for (uint64_t t = 0; t <= 1'000'000; t += 1000) {
    sim.t = t;
    s.run_until(t);
    board.t += 5000;  // the board idles 5 ms of its own time waiting for the next sample
  }
  EXPECT_NEAR(s.total_load_permille(), 100u, 1u);  // 100 us per 1 ms of schedule time
  char row[kRowBufferSize];
  s.format_row(s.table_rows() - 1, row);
  EXPECT_NE(std::string(row).find("Total CPU load 10.0% over 1000 ms"), std::string::npos) << row;
}

TEST(Scheduler, RunOnceRunsWholeChainThenOneTaskPerCall) {
  FakeClock clock;
  std::vector<std::string> log;
  Probe imu{nullptr, 0, 0, &log, "imu"}, mix{nullptr, 0, 0, &log, "mix"};
  Probe a{nullptr, 0, 0, &log, "a"}, b{nullptr, 0, 0, &log, "b"};
  const std::array tasks{chain_task("imu", 50, probe_fn, &imu),
                         chain_task("mix", 50, probe_fn, &mix),
                         periodic_task("a", 100, 2, 100, probe_fn, &a),
                         periodic_task("b", 100, 3, 100, probe_fn, &b)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  EXPECT_TRUE(s.run_once());
  EXPECT_EQ(log, (std::vector<std::string>{"imu", "mix"}));
  EXPECT_TRUE(s.run_once());
  EXPECT_TRUE(s.run_once());
  EXPECT_FALSE(s.run_once());  // nothing due until the clock moves
  EXPECT_EQ(log, (std::vector<std::string>{"imu", "mix", "b", "a"}));
  clock.t = 1000;
  EXPECT_TRUE(s.run_once());
  EXPECT_EQ(log.back(), "mix");
}

TEST(Scheduler, GyroLockedChainRunsOncePerSample) {
  FakeClock clock;
  Probe chain, att;
  const std::array tasks{chain_task("gyro", 100, probe_fn, &chain),
                         periodic_task("attitude", 500, 5, 100, probe_fn, &att)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  s.set_chain_locked_to_samples(true);
  // Samples wander by +-3 us around 1 kHz: a clock-paced chain would miss some of them.
  const int wobble[] = {0, 3, -3, 2, -1};
  for (int k = 0; k < 100; ++k) {
    const uint64_t t = static_cast<uint64_t>(k * 1000 + 10 + wobble[k % 5]);
    clock.t = t;
    s.notify_gyro_sample(t);
    s.run_until(t);
  }
  EXPECT_EQ(chain.calls, 100u);
  EXPECT_EQ(s.stats(0).missed.value, 0u);
  EXPECT_EQ(chain.last.due_us, 99'010u + static_cast<uint64_t>(wobble[4]) - 0u);
  // Two samples without a run in between: one missed.
  s.notify_gyro_sample(100'010);
  s.notify_gyro_sample(101'010);
  clock.t = 101'010;
  s.run_until(101'010);
  EXPECT_EQ(s.stats(0).missed.value, 1u);
  EXPECT_EQ(chain.calls, 101u);
  EXPECT_EQ(s.run_until(101'010), 0u);  // no new sample, nothing else due
  // Back to clock pacing: due at the next call, then every 1 ms, no burst of missed slots.
  s.set_chain_locked_to_samples(false);
  const uint32_t before = chain.calls;
  lockstep(clock, s, 200'000, 210'000, 1000);
  EXPECT_EQ(chain.calls - before, 10u);
  EXPECT_EQ(s.stats(0).missed.value, 1u);
}

TEST(Scheduler, DisabledTaskNeverRunsAndResumesWhenEnabled) {
  FakeClock clock;
  Probe p;
  const std::array tasks{periodic_task("telemetry", 100, 5, 100, probe_fn, &p)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  ASSERT_TRUE(s.set_enabled(0, false));
  lockstep(clock, s, 0, 100'000, 1000);
  EXPECT_EQ(p.calls, 0u);
  ASSERT_TRUE(s.set_enabled(0, true));
  lockstep(clock, s, 100'000, 200'000, 1000);
  EXPECT_EQ(p.calls, 10u);
  EXPECT_EQ(s.stats(0).missed.value, 0u);
  EXPECT_FALSE(s.set_enabled(3, true));
}

TEST(Scheduler, SetRateChangesFrequencyAndRejectsChainOrZero) {
  FakeClock clock;
  Probe chain, p;
  const std::array tasks{chain_task("gyro", 100, probe_fn, &chain),
                         periodic_task("telemetry", 100, 5, 100, probe_fn, &p)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  lockstep(clock, s, 0, 100'000, 1000);
  EXPECT_EQ(p.calls, 10u);
  ASSERT_TRUE(s.set_rate_hz(1, 20));
  lockstep(clock, s, 100'000, 200'000, 1000);
  EXPECT_EQ(p.calls, 12u);
  EXPECT_EQ(s.set_rate_hz(1, 0).error(), Error::kBadRate);
  EXPECT_EQ(s.set_rate_hz(0, 10).error(), Error::kBadIndex);
}

TEST(Scheduler, InitRejectsBadTablesAndNamesTheEntry) {
  FakeClock clock;
  Probe p;
  Scheduler s(clock);
  {
    const std::array t{periodic_task("ok", 10, 1, 10, probe_fn, &p),
                       periodic_task("ok", 10, 1, 10, probe_fn, &p)};
    EXPECT_EQ(s.init(t).error(), Error::kBadName);
    EXPECT_EQ(s.failed_index(), 1u);
  }
  {
    const std::array t{periodic_task("a_name_far_too_long", 10, 1, 10, probe_fn, &p)};
    EXPECT_EQ(s.init(t).error(), Error::kBadName);
  }
  {
    const std::array t{periodic_task("", 10, 1, 10, probe_fn, &p)};
    EXPECT_EQ(s.init(t).error(), Error::kBadName);
  }
  {
    const std::array t{periodic_task("nocb", 10, 1, 10, nullptr, &p)};
    EXPECT_EQ(s.init(t).error(), Error::kNoCallback);
  }
  {
    const std::array t{periodic_task("zero", 0, 1, 10, probe_fn, &p)};
    EXPECT_EQ(s.init(t).error(), Error::kBadRate);
  }
  {
    const std::array t{periodic_task("nobudget", 10, 1, 0, probe_fn, &p)};
    EXPECT_EQ(s.init(t).error(), Error::kBadBudget);
  }
  {
    TaskDef d = sliced_task("net", 10, 1, 10, +[](void*, const TaskTick&) { return true; }, nullptr);
    d.realtime_chain = true;
    const std::array t{d};
    EXPECT_EQ(s.init(t).error(), Error::kSlicedInChain);
  }
  {
    std::array<TaskDef, kMaxTasks + 1> t{};
    EXPECT_EQ(s.init(t).error(), Error::kTooManyTasks);
  }
  EXPECT_STRNE(to_string(Error::kBadRate), "");
  EXPECT_EQ(s.task_count(), 0u);  // nothing installed by a failed init
}

struct CaptureConsole final : canopy::hal::Console {
  std::string text;
  std::size_t read(std::span<char>) override { return 0; }
  void write(std::span<const char> t) override { text.append(t.data(), t.size()); }
};

TEST(Scheduler, TaskTableFormatsLikeBetaflight) {
  FakeClock clock;
  Probe chain{&clock, 0, 120}, att{&clock, 0, 30};
  const std::array tasks{chain_task("gyro_chain", 100, probe_fn, &chain),
                         periodic_task("attitude", 500, 5, 100, probe_fn, &att)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  lockstep(clock, s, 0, 1'000'000, 1000);
  CaptureConsole out;
  s.format_tasks(out);
  const std::string& t = out.text;
  EXPECT_NE(t.find("rate/hz"), std::string::npos);
  EXPECT_NE(t.find("max/us"), std::string::npos);
  EXPECT_NE(t.find("avg/us"), std::string::npos);
  EXPECT_NE(t.find("load%"), std::string::npos);
  EXPECT_NE(t.find("late"), std::string::npos);
  // gyro_chain row: rate 1000, max 120, avg 120, load 12.0 %, overrun 1000 (budget 100).
  const auto row = t.find("00 gyro_chain");
  ASSERT_NE(row, std::string::npos);
  const std::string line = t.substr(row, t.find("\r\n", row) - row);
  EXPECT_NE(line.find(" 1000 "), std::string::npos) << line;
  EXPECT_NE(line.find(" 120 "), std::string::npos) << line;
  EXPECT_NE(line.find("12.0"), std::string::npos) << line;
  EXPECT_NE(t.find("01 attitude"), std::string::npos);
  EXPECT_NE(t.find("Total CPU load 13.5%"), std::string::npos) << t;
  EXPECT_EQ(s.table_rows(), 4u);
  char small[8];
  EXPECT_LT(s.format_row(1, small), sizeof small);  // truncates safely, NUL-terminated
  EXPECT_EQ(s.format_row(9, small), 0u);
}

}  // namespace

// ---- deadline-aware background work (run_once on the board's clock, run_background_until) ----

// A sliced job of `units` calls, each burning `burn_us` of the fake clock.
struct SliceProbe {
  FakeClock* clock = nullptr;
  uint32_t burn_us = 0;
  uint32_t units = 0;
  uint32_t done = 0;
  uint32_t calls = 0;
  uint32_t jobs = 0;
  bool step(const TaskTick&) {
    ++calls;
    clock->t += burn_us;
    if (++done < units) return false;
    done = 0;
    ++jobs;
    return true;
  }
};

TEST(SchedulerDeadline, SlicedTaskRunsCallsWhileTheNextFitsBeforeTheChain) {
  FakeClock clock;
  Probe chain{&clock, 0, 50};
  SliceProbe net{&clock, 100, 1000};
  const std::array tasks{chain_task("gyro", 100, probe_fn, &chain),
                         sliced_task("net", 10, 1, 200, &member_slice<SliceProbe, &SliceProbe::step>, &net)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));          // 1 kHz chain: due at 0, 1000, 2000, ...
  ASSERT_TRUE(s.run_once());           // chain 0..50
  ASSERT_TRUE(s.run_once());           // net from 50: the first call's duration is unknown
  // After each call (100 us) the next is expected to take 100 us: calls start at 50, 150, ...,
  // 850; one at 950 would end at 1050, past the chain's due time.
  EXPECT_EQ(net.calls, 9u);
  EXPECT_EQ(clock.t, 950u);
  EXPECT_EQ(s.expected_us(1), 100u);
  EXPECT_FALSE(s.run_once());          // 950 + 100 > 1000: nothing fits, nothing runs
  EXPECT_EQ(net.calls, 9u);
  clock.t = 1000;
  ASSERT_TRUE(s.run_once());           // the chain, on time
  EXPECT_EQ(s.stats(0).late.value, 0u);
  EXPECT_EQ(s.stats(0).max_jitter_us, 0u);
  ASSERT_TRUE(s.run_once());           // 1050..1950: 9 more calls
  EXPECT_EQ(net.calls, 18u);
  EXPECT_EQ(s.stats(1).runs.value, 18u);   // a run is one call of the task
  EXPECT_EQ(s.stats(1).max_exec_us, 100u);
  EXPECT_EQ(s.stats(1).overruns.value, 0u);
}

TEST(SchedulerDeadline, TaskThatNeverFitsRunsAtTheWindowsStart) {
  FakeClock clock;
  Probe chain{&clock, 0, 100};
  Probe big{&clock, 0, 1200};      // longer than the whole 1 ms period
  Probe small{&clock, 0, 10};
  const std::array tasks{chain_task("gyro", 200, probe_fn, &chain),
                         periodic_task("big", 50, 5, 2000, probe_fn, &big),
                         periodic_task("small", 500, 1, 100, probe_fn, &small)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  for (uint64_t i = 0; i < 200'000 && clock.t < 100'000; ++i) {
    (void)s.run_once();
    clock.t += 1;   // the main loop's own cost
  }
  // big runs every 20 ms (it never fits, so only at a window's start) and small still runs
  // at its rate in the windows big leaves.
  EXPECT_GE(big.calls, 4u);
  EXPECT_GE(small.calls, 40u);
  EXPECT_EQ(s.stats(1).missed.value, 0u);
  EXPECT_EQ(s.expected_us(1), 1200u);
}

TEST(SchedulerDeadline, PeriodicTaskWaitsWhenItWouldDelayTheChain) {
  FakeClock clock;
  Probe chain{&clock, 0, 20};
  Probe telem{&clock, 0, 300};
  const std::array tasks{chain_task("gyro", 100, probe_fn, &chain),
                         periodic_task("telem", 50, 1, 400, probe_fn, &telem)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  ASSERT_TRUE(s.run_once());          // chain 0..20
  ASSERT_TRUE(s.run_once());          // telem 20..320: learns 300 us
  clock.t = 20'000;
  ASSERT_TRUE(s.run_once());          // chain at 20 ms .. 20,020 (late: the clock jumped)
  const uint32_t late0 = s.stats(0).late.value;
  clock.t = 20'800;                   // telem due since 20 ms: 800 + 300 > 1000
  EXPECT_FALSE(s.run_once());
  EXPECT_EQ(telem.calls, 1u);
  clock.t = 21'000;
  ASSERT_TRUE(s.run_once());          // chain on time
  ASSERT_TRUE(s.run_once());          // telem at the window's start
  EXPECT_EQ(telem.calls, 2u);
  EXPECT_EQ(s.stats(0).late.value, late0);   // the 21 ms start was on time
}

TEST(SchedulerDeadline, BackgroundUntilStopsBeforeTheDeadlineAndIsForcedAfterDeferrals) {
  FakeClock sched, board;
  SliceProbe net{&board, 100, 100'000};
  const std::array tasks{chain_task("gyro", 100, probe_fn, nullptr),
                         sliced_task("net", 10, 1, 200, &member_slice<SliceProbe, &SliceProbe::step>, &net)};
  Probe chain{&board, 0, 0};
  std::array<TaskDef, 2> t = tasks;
  t[0].ctx = &chain;
  Scheduler s(sched);
  ASSERT_TRUE(s.init(t));
  s.set_measurement_clock(&board);
  s.set_chain_locked_to_samples(true);
  s.notify_gyro_sample(0);
  ASSERT_EQ(s.run_until(0), 2u);      // chain, then the net's first call (lockstep: one)
  ASSERT_EQ(net.calls, 1u);
  EXPECT_EQ(s.run_background_until(board.t + 450), 4u);   // 100 us each, the 5th would end past
  EXPECT_EQ(net.calls, 5u);
  // A window too short for a call: skipped 16 times, then the call runs at a window's start.
  const uint64_t t0 = board.t;
  for (int k = 0; k < 16; ++k) EXPECT_EQ(s.run_background_until(board.t + 50), 0u);
  EXPECT_EQ(board.t, t0);
  EXPECT_EQ(s.run_background_until(board.t + 50), 1u);
  EXPECT_EQ(net.calls, 6u);
}

TEST(SchedulerDeadline, LockstepRunUntilCallsASlicedTaskOncePerPass) {
  FakeClock clock, wall;
  SliceProbe net{&wall, 10, 40};
  const std::array tasks{sliced_task("net", 20, 1, 200, &member_slice<SliceProbe, &SliceProbe::step>, &net)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(tasks));
  s.set_measurement_clock(&wall);
  lockstep(clock, s, 0, 100'000, 1000);
  EXPECT_EQ(net.calls, 80u);   // one call per 1 ms pass (jobs at 0 and 50 ms), whatever the host's timing
  EXPECT_EQ(net.jobs, 2u);
}

TEST(SchedulerDeadline, BackToBackSlicedJobStartsAtOnceWhenItOutlastsItsPeriod) {
  // A 10 Hz job of 150 one-millisecond slices: slot-bound it runs every other slot (5 Hz);
  // back to back, one job right after the other (1000 / 150 ms = 6.67 Hz).
  for (const bool b2b : {false, true}) {
    FakeClock clock;
    SliceProbe net{&clock, 0, 150};
    const std::array tasks{sliced_task("net", 10, 1, 200, &member_slice<SliceProbe, &SliceProbe::step>, &net)};
    Scheduler s(clock);
    ASSERT_TRUE(s.init(tasks));
    ASSERT_TRUE(s.set_back_to_back(0, b2b));
    lockstep(clock, s, 0, 1'500'000, 1000);
    // Slot-bound: jobs start at 0, 200, ..., 1400 ms (the last unfinished); back to back at
    // 0, 150, 300, ..., 1350 ms.
    EXPECT_EQ(net.jobs, b2b ? 10u : 7u) << b2b;
    EXPECT_EQ(net.calls, b2b ? 1500u : 1150u) << b2b;
  }
  FakeClock clock;
  Probe p;
  const std::array periodic{periodic_task("p", 10, 1, 100, probe_fn, &p)};
  Scheduler s(clock);
  ASSERT_TRUE(s.init(periodic));
  EXPECT_EQ(s.set_back_to_back(0, true).error(), Error::kBadIndex);   // sliced tasks only
}
