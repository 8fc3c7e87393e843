#include "firmware/console/console.hpp"

#include <gtest/gtest.h>

#include <array>
#include <deque>
#include <random>
#include <string>
#include <vector>

#include "tests/unit/params/memory_storage.hpp"

namespace {
using namespace canopy;
using console::Args;
using console::Cli;
using console::Output;

// Scripted terminal: bytes to read, everything written captured.
struct FakeConsole final : hal::Console {
  std::deque<char> input;
  std::string output;
  std::size_t read(std::span<char> out) override {
    std::size_t n = 0;
    while (n < out.size() && !input.empty()) {
      out[n++] = input.front();
      input.pop_front();
    }
    return n;
  }
  void write(std::span<const char> t) override { output.append(t.data(), t.size()); }
  void type(std::string_view s) { input.insert(input.end(), s.begin(), s.end()); }
  std::string take() {
    std::string s;
    s.swap(output);
    return s;
  }
};

constexpr const char* kModes[] = {"RATE", "ANGLE"};
constexpr params::ParamDef kParams[] = {
    params::int_param("loop_rate", 1000, 100, 8000, "Hz", "gyro loop rate"),
    params::float_param("rate_roll_p", 0.15f, 0.0f, 1.0f, "", "roll rate P gain"),
    params::float_param("rate_pitch_p", 0.15f, 0.0f, 1.0f, "", "pitch rate P gain"),
    params::bool_param("airmode", true, "airmode"),
    params::enum_param("mode_default", 1, kModes, "mode after arming"),
};

struct Recorder {
  int calls = 0;
  std::vector<std::string> args;
};
void record_cmd(void* ctx, Args args, Output& out) {
  auto* r = static_cast<Recorder*>(ctx);
  ++r->calls;
  r->args.assign(args.begin(), args.end());
  out.println("status ok");
}

struct Fixture : ::testing::Test {
  FakeConsole term;
  Cli cli{term, Cli::Config{"0.1.0-test", "# ", false}};
  params::ParamStore store;
  test::MemoryStorage storage{1024};
  void SetUp() override {
    ASSERT_TRUE(store.add_group(kParams));
    cli.attach_params(&store, &storage);
  }
  std::string run(std::string_view line) {
    term.take();
    cli.execute(line);
    return term.take();
  }
  std::string type(std::string_view bytes) {
    term.take();
    term.type(bytes);
    while (!term.input.empty() || cli.busy()) cli.poll();
    return term.take();
  }
};

using ConsoleCli = Fixture;

TEST_F(ConsoleCli, HelpListsBuiltinsAndRegisteredCommands) {
  Recorder r;
  ASSERT_TRUE(cli.register_command({"status", "show vehicle status", record_cmd, &r}));
  const std::string out = run("help");
  for (const char* name : {"help", "version", "get", "set", "save", "defaults", "tasks", "status"}) {
    const bool at_line_start =
        out.rfind(name, 0) == 0 || out.find(std::string("\r\n") + name + " ") != std::string::npos;
    EXPECT_TRUE(at_line_start) << name << "\n" << out;
  }
  EXPECT_NE(out.find("show vehicle status"), std::string::npos);
}

TEST_F(ConsoleCli, VersionPrintsConfiguredVersion) {
  EXPECT_NE(run("version").find("0.1.0-test"), std::string::npos);
}

TEST_F(ConsoleCli, RegisteredCommandReceivesArgumentsAfterItsName) {
  Recorder r;
  ASSERT_TRUE(cli.register_command({"arm", "arm motors", record_cmd, &r}));
  const std::string out = run("ARM  now   please");
  EXPECT_EQ(r.calls, 1);
  EXPECT_EQ(r.args, (std::vector<std::string>{"now", "please"}));
  EXPECT_NE(out.find("status ok\r\n"), std::string::npos);
}

TEST_F(ConsoleCli, RegistrationRefusesDuplicatesBuiltinsBadNamesAndOverflow) {
  Recorder r;
  EXPECT_TRUE(cli.register_command({"status", "", record_cmd, &r}));
  EXPECT_EQ(cli.register_command({"STATUS", "", record_cmd, &r}).error(), console::Error::kDuplicateName);
  EXPECT_EQ(cli.register_command({"set", "", record_cmd, &r}).error(), console::Error::kDuplicateName);
  EXPECT_EQ(cli.register_command({"two words", "", record_cmd, &r}).error(), console::Error::kBadName);
  EXPECT_EQ(cli.register_command({"", "", record_cmd, &r}).error(), console::Error::kBadName);
  EXPECT_EQ(cli.register_command({"a_very_long_command_name", "", record_cmd, &r}).error(),
            console::Error::kBadName);
  EXPECT_EQ(cli.register_command({"nohandler", "", nullptr, &r}).error(), console::Error::kNoHandler);
  static char names[console::kMaxCommands][8];
  std::size_t added = 1;
  for (std::size_t i = 0; i < console::kMaxCommands; ++i) {
    std::snprintf(names[i], sizeof names[i], "c%zu", i);
    if (cli.register_command({names[i], "", record_cmd, &r})) ++added;
  }
  EXPECT_EQ(added, console::kMaxCommands);
  EXPECT_EQ(cli.register_command({"extra", "", record_cmd, &r}).error(), console::Error::kTableFull);
}

TEST_F(ConsoleCli, UnknownCommandGivesErrorLine) {
  const std::string out = run("fly_to_the_moon 3");
  EXPECT_EQ(out, "error: unknown command 'fly_to_the_moon', type 'help'\r\n");
  EXPECT_EQ(cli.errors(), 1u);
}

TEST_F(ConsoleCli, GetShowsAllOneOrMatchingParameters) {
  const std::string all = run("get");
  EXPECT_NE(all.find("loop_rate = 1000\r\n"), std::string::npos);
  EXPECT_NE(all.find("airmode = ON\r\n"), std::string::npos);
  EXPECT_NE(all.find("mode_default = ANGLE\r\n"), std::string::npos);
  const std::string one = run("get loop_rate");
  EXPECT_NE(one.find("loop_rate = 1000"), std::string::npos);
  EXPECT_NE(one.find("default 1000"), std::string::npos);
  EXPECT_NE(one.find("[100, 8000] Hz"), std::string::npos);
  EXPECT_NE(one.find("gyro loop rate"), std::string::npos);
  const std::string some = run("get _p");
  EXPECT_NE(some.find("rate_roll_p = 0.15"), std::string::npos);
  EXPECT_NE(some.find("rate_pitch_p = 0.15"), std::string::npos);
  EXPECT_EQ(some.find("loop_rate"), std::string::npos);
  EXPECT_EQ(run("get nothing_like_it"), "error: unknown parameter 'nothing_like_it'\r\n");
  EXPECT_NE(run("get a b").find("error: usage: get [name]"), std::string::npos);
}

TEST_F(ConsoleCli, SetAcceptsBothSpellings) {
  EXPECT_EQ(run("set loop_rate = 2000"), "loop_rate = 2000\r\n");
  EXPECT_EQ(*store.get_int("loop_rate"), 2000);
  EXPECT_EQ(run("set loop_rate 4000"), "loop_rate = 4000\r\n");
  EXPECT_EQ(*store.get_int("loop_rate"), 4000);
  EXPECT_EQ(run("set loop_rate=8000"), "loop_rate = 8000\r\n");
  EXPECT_EQ(run("set mode_default = rate"), "mode_default = RATE\r\n");
  EXPECT_EQ(run("set airmode off"), "airmode = OFF\r\n");
}

TEST_F(ConsoleCli, SetOutOfRangeIsRefusedWithReasonAndValueKept) {
  EXPECT_EQ(run("set rate_roll_p = 9999"), "error: rate_roll_p: 9999 out of range [0, 1]\r\n");
  EXPECT_FLOAT_EQ(*store.get_float("rate_roll_p"), 0.15f);
  EXPECT_EQ(run("set rate_roll_p = nan"), "error: rate_roll_p: 'nan' is not a finite number\r\n");
  EXPECT_EQ(run("set bogus = 1"), "error: unknown parameter 'bogus'\r\n");
  EXPECT_EQ(run("set mode_default = HOVER"),
            "error: mode_default: 'HOVER' is not one of RATE, ANGLE\r\n");
}

TEST_F(ConsoleCli, SetWithMissingPiecesExplainsUsage) {
  EXPECT_NE(run("set").find("error: usage: set <name> = <value>"), std::string::npos);
  EXPECT_NE(run("set loop_rate").find("error: set loop_rate: missing value"), std::string::npos);
  EXPECT_NE(run("set loop_rate =").find("error: set loop_rate: missing value"), std::string::npos);
  EXPECT_NE(run("set = 5").find("error: usage"), std::string::npos);
  EXPECT_NE(run("set a = b c").find("error: usage"), std::string::npos);
  EXPECT_EQ(*store.get_int("loop_rate"), 1000);
}

TEST_F(ConsoleCli, SaveAndDefaultsPersistThroughStorage) {
  run("set loop_rate = 2000");
  EXPECT_NE(run("save").find("saved 5 parameters"), std::string::npos);
  params::ParamStore other;
  ASSERT_TRUE(other.add_group(kParams));
  EXPECT_EQ(other.load(storage).status, params::LoadStatus::kLoaded);
  EXPECT_EQ(*other.get_int("loop_rate"), 2000);
  EXPECT_NE(run("defaults").find("reset to defaults and saved"), std::string::npos);
  EXPECT_EQ(*store.get_int("loop_rate"), 1000);
  other.load(storage);
  EXPECT_EQ(*other.get_int("loop_rate"), 1000);
  run("set loop_rate = 3000");
  run("save");
  EXPECT_NE(run("defaults nosave").find("not saved"), std::string::npos);
  other.load(storage);
  EXPECT_EQ(*other.get_int("loop_rate"), 3000);
  EXPECT_NE(run("defaults please").find("error: usage"), std::string::npos);
  storage.fail_writes = true;
  EXPECT_NE(run("save").find("error: save failed: storage read/write failed"), std::string::npos);
}

const char* armed_guard(void* ctx) { return *static_cast<bool*>(ctx) ? "vehicle is armed" : nullptr; }

TEST_F(ConsoleCli, WriteGuardRefusesChangesWhileArmed) {
  bool armed = true;
  cli.set_write_guard(armed_guard, &armed);
  EXPECT_EQ(run("set loop_rate = 2000"), "error: set refused: vehicle is armed\r\n");
  EXPECT_EQ(*store.get_int("loop_rate"), 1000);
  EXPECT_NE(run("save").find("refused"), std::string::npos);
  EXPECT_NE(run("defaults").find("refused"), std::string::npos);
  EXPECT_NE(run("get loop_rate").find("= 1000"), std::string::npos);  // reading is fine
  armed = false;
  EXPECT_EQ(run("set loop_rate = 2000"), "loop_rate = 2000\r\n");
}

TEST_F(ConsoleCli, MissingCollaboratorsAreErrorsNotCrashes) {
  FakeConsole t2;
  Cli bare(t2, Cli::Config{"x", "", false});
  for (const char* line : {"get", "set a = 1", "save", "defaults", "tasks"}) {
    t2.output.clear();
    bare.execute(line);
    EXPECT_EQ(t2.output.rfind("error: ", 0), 0u) << line << ": " << t2.output;
  }
}

struct SimClock final : hal::Clock {
  uint64_t t = 0;
  uint64_t now_us() const override { return t; }
};

TEST_F(ConsoleCli, TasksPrintsSchedulerTableAndCanReset) {
  SimClock clock;
  scheduler::Scheduler sched(clock);
  struct Burn {
    SimClock* c;
    void step(const scheduler::TaskTick&) { c->t += 80; }
  } burn{&clock};
  const std::array tasks{
      scheduler::chain_task("rate_chain", 100, &scheduler::member<Burn, &Burn::step>, &burn),
      scheduler::periodic_task("cli", 100, 1, 500, &Cli::scheduler_task, &cli)};
  ASSERT_TRUE(sched.init(tasks));
  cli.attach_scheduler(&sched);
  for (uint64_t t = 0; t < 100'000; t += 1000) {
    clock.t = t;
    sched.run_until(t);
  }
  const std::string out = run("tasks");
  EXPECT_NE(out.find("rate/hz"), std::string::npos);
  EXPECT_NE(out.find("00 rate_chain"), std::string::npos);
  EXPECT_NE(out.find("01 cli"), std::string::npos);
  EXPECT_NE(out.find("Total CPU load 8.0%"), std::string::npos) << out;
  EXPECT_NE(run("tasks reset").find("reset"), std::string::npos);
  EXPECT_EQ(sched.stats(0).runs.value, 0u);
  EXPECT_NE(run("tasks now").find("error: usage"), std::string::npos);
}

std::size_t count(const std::string& s, std::string_view what) {
  std::size_t n = 0;
  for (std::size_t at = s.find(what); at != std::string::npos; at = s.find(what, at + what.size())) ++n;
  return n;
}

TEST_F(ConsoleCli, ListingsComeOneRowPerPollAndTheNextLineWaitsForTheirEnd) {
  SimClock clock;
  scheduler::Scheduler sched(clock);
  const std::array tasks{scheduler::periodic_task("cli", 100, 1, 500, &Cli::scheduler_task, &cli),
                         scheduler::periodic_task("other", 50, 1, 500, &Cli::scheduler_task, &cli)};
  ASSERT_TRUE(sched.init(tasks));
  cli.attach_scheduler(&sched);
  term.take();
  term.type("tasks\rversion\r");
  std::vector<std::string> polls;
  for (int i = 0; i < 10; ++i) {
    cli.poll();
    polls.push_back(term.take());
  }
  // header, two task rows, the total: one a poll; then the prompt; then the waiting line.
  ASSERT_EQ(sched.table_rows(), 4u);
  EXPECT_NE(polls[0].find("rate/hz"), std::string::npos) << polls[0];
  EXPECT_NE(polls[1].find("00 cli"), std::string::npos) << polls[1];
  EXPECT_NE(polls[2].find("01 other"), std::string::npos) << polls[2];
  EXPECT_NE(polls[3].find("Total CPU load"), std::string::npos) << polls[3];
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(count(polls[i], "\r\n"), 1u) << "poll " << i << ": " << polls[i];
    EXPECT_EQ(polls[i].find("Canopy"), std::string::npos) << "the next line ran during the listing";
  }
  EXPECT_EQ(polls[3].substr(polls[3].size() - 2), "# ");   // the prompt after the last row
  EXPECT_NE(polls[4].find("# Canopy 0.1.0-test"), std::string::npos) << polls[4];
  for (int i = 5; i < 10; ++i) EXPECT_TRUE(polls[i].empty()) << polls[i];
  EXPECT_FALSE(cli.busy());
  EXPECT_EQ(cli.lines(), 2u);
}

TEST_F(ConsoleCli, GetListsAllOrMatchingParametersARowAPoll) {
  term.take();
  term.type("get\r");
  std::size_t polls = 0;
  std::string all;
  for (; polls < 20 && (polls == 0 || cli.busy()); ++polls) {
    cli.poll();
    const std::string out = term.take();
    EXPECT_LE(count(out, "\r\n"), 1u) << out;
    all += out;
  }
  EXPECT_EQ(polls, store.size());
  for (std::size_t i = 0; i < store.size(); ++i) EXPECT_EQ(count(all, std::string(store.def(i).name) + " = "), 1u) << all;
  const std::string part = type("get _p\r");
  EXPECT_EQ(count(part, " = "), 2u) << part;   // rate_roll_p, rate_pitch_p
  EXPECT_NE(part.find("rate_pitch_p = 0.15"), std::string::npos) << part;
  EXPECT_NE(type("get nosuch\r").find("error: unknown parameter 'nosuch'"), std::string::npos);
  EXPECT_FALSE(cli.busy());
}

bool three_rows(void* ctx, std::size_t row, Output& out) {
  ++*static_cast<int*>(ctx);
  out.println("row %u", static_cast<unsigned>(row));
  return row + 1 < 3;
}
bool endless_rows(void*, std::size_t row, Output& out) {
  out.println("row %u", static_cast<unsigned>(row));
  return true;
}

TEST_F(ConsoleCli, ARowCommandWritesARowAPollAndAnEndlessOneIsCut) {
  int calls = 0;
  ASSERT_TRUE(cli.register_command({"rows", "three rows", nullptr, &calls, three_rows}));
  ASSERT_TRUE(cli.register_command({"endless", "never says it is done", nullptr, nullptr, endless_rows}));
  EXPECT_EQ(cli.register_command({"both", "", record_cmd, nullptr, three_rows}).error(), console::Error::kNoHandler);
  term.take();
  term.type("rows\r");
  std::vector<std::string> polls;
  for (int i = 0; i < 4; ++i) {
    cli.poll();
    polls.push_back(term.take());
  }
  EXPECT_EQ(polls[0], "row 0\r\n");
  EXPECT_EQ(polls[1], "row 1\r\n");
  EXPECT_EQ(polls[2], "row 2\r\n# ");
  EXPECT_TRUE(polls[3].empty());
  EXPECT_EQ(calls, 3);
  EXPECT_NE(type("rows now\r").find("error: rows takes no arguments"), std::string::npos);
  const std::string out = run("endless");   // execute() writes it whole: bounded by kMaxCommandRows
  EXPECT_EQ(count(out, "\r\n"), console::kMaxCommandRows);
  EXPECT_FALSE(cli.busy());
}

TEST_F(ConsoleCli, ExecuteWritesAListingWhole) {
  const std::string out = run("help");
  EXPECT_FALSE(cli.busy());
  EXPECT_GE(count(out, "\r\n"), 7u) << out;
}

TEST_F(ConsoleCli, SchedulerTaskAdapterPollsInput) {
  SimClock clock;
  scheduler::Scheduler sched(clock);
  const std::array tasks{scheduler::periodic_task("cli", 100, 1, 500, &Cli::scheduler_task, &cli)};
  ASSERT_TRUE(sched.init(tasks));
  term.type("set loop_rate 500\r\n");
  sched.run_until(0);
  EXPECT_EQ(*store.get_int("loop_rate"), 500);
  EXPECT_EQ(cli.lines(), 1u);  // CR LF is one line end
}

TEST_F(ConsoleCli, BackspaceEditsTheLine) {
  type("set loop_ratX\be 20000\x7f\r");
  EXPECT_EQ(*store.get_int("loop_rate"), 2000);
  type("\b\b\bget loop_rate\r");  // backspace on an empty line is harmless
  EXPECT_EQ(cli.errors(), 0u);
}

TEST_F(ConsoleCli, OverlongLineIsRejectedNotTruncated) {
  // If the line were silently cut at the buffer size, the set at its start would run.
  std::string line = "set loop_rate = 2000";
  line.append(console::kLineCapacity, ' ');
  line += "x\r";
  const std::string out = type(line);
  EXPECT_NE(out.find("error: line too long (more than 128 characters), ignored"), std::string::npos);
  EXPECT_EQ(*store.get_int("loop_rate"), 1000);
  // The next line works normally.
  type("set loop_rate = 3000\r");
  EXPECT_EQ(*store.get_int("loop_rate"), 3000);
  // A line of exactly the capacity is accepted.
  std::string exact = "get loop_rate";
  exact.append(console::kLineCapacity - exact.size(), ' ');
  EXPECT_EQ(type(exact + "\r").find("error"), std::string::npos);
}

TEST_F(ConsoleCli, BinaryBytesInLineGiveErrorAndLineIsIgnored) {
  const std::string out = type(std::string("set loop_rate\x01 = 2000\r"));
  EXPECT_NE(out.find("error: non-printable byte 0x01 at column 14, line ignored"), std::string::npos) << out;
  EXPECT_EQ(*store.get_int("loop_rate"), 1000);
  const std::string hi = type(std::string("get \xff\xfe\r"));
  EXPECT_NE(hi.find("non-printable byte 0xFF at column 5"), std::string::npos) << hi;
  const std::string direct = run(std::string_view("get\0x", 5));
  EXPECT_NE(direct.find("non-printable byte 0x00"), std::string::npos);
}

TEST_F(ConsoleCli, EscapeSequencesAndCtrlCAreHandled) {
  // Up-arrow (ESC [ A) and Delete (ESC [ 3 ~) are skipped; Ctrl-C discards the line so far.
  type("\x1b[Aset loop_rate\x1b[3~ = 2000\r");
  EXPECT_EQ(*store.get_int("loop_rate"), 2000);
  type("set loop_rate = 4000\x03get loop_rate\r");
  EXPECT_EQ(*store.get_int("loop_rate"), 2000);
  EXPECT_EQ(cli.errors(), 0u);
}

TEST_F(ConsoleCli, TooManyArgumentsIsAnError) {
  EXPECT_EQ(run("get 1 2 3 4 5 6 7 8 9"), "error: too many arguments (at most 8)\r\n");
  Recorder r;
  ASSERT_TRUE(cli.register_command({"status", "", record_cmd, &r}));
  run("status 1 2 3 4 5 6 7 8");
  EXPECT_EQ(r.args.size(), 8u);
}

TEST_F(ConsoleCli, EchoAndPromptForInteractiveTerminals) {
  FakeConsole t2;
  Cli interactive(t2, Cli::Config{"x", "# ", true});
  interactive.greet();
  EXPECT_NE(t2.output.find("type 'help'"), std::string::npos);
  t2.output.clear();
  t2.type("vx\bersion\r");
  interactive.poll();
  EXPECT_EQ(t2.output.rfind("vx\b \bersion\r\n# Canopy x\r\n# ", 0), 0u) << t2.output;
}

TEST_F(ConsoleCli, PollReadsABoundedNumberOfBytes) {
  term.type(std::string(1000, 'a'));
  cli.poll();
  EXPECT_EQ(term.input.size(), 1000u - console::kMaxBytesPerPoll);
}

TEST(ConsoleOutput, LongOutputIsCutAndMarked) {
  FakeConsole term;
  Output out(term);
  const std::string big(1000, 'z');
  out.print("%s", big.c_str());
  EXPECT_EQ(term.output.size(), console::kOutputBufferSize - 1);
  EXPECT_EQ(term.output.substr(term.output.size() - 3), "...");
  EXPECT_EQ(out.truncations(), 1u);
  term.output.clear();
  out.error("bad %d", 7);
  EXPECT_EQ(term.output, "error: bad 7\r\n");
  EXPECT_EQ(out.errors(), 1u);
}

TEST_F(ConsoleCli, RandomBytesNeverCrashAndAlwaysAnswer) {
  Recorder r;
  ASSERT_TRUE(cli.register_command({"status", "", record_cmd, &r}));
  std::mt19937 rng(12345);
  std::uniform_int_distribution<int> byte(0, 255);
  std::string noise;
  for (int i = 0; i < 200'000; ++i) noise.push_back(static_cast<char>(byte(rng)));
  term.type(noise);
  for (int i = 0; i < 2000 && !term.input.empty(); ++i) cli.poll();
  EXPECT_TRUE(term.input.empty());
  EXPECT_GT(cli.lines(), 100u);  // ~2 line ends per 256 random bytes
  // Parameters stay valid whatever happened.
  for (std::size_t i = 0; i < store.size(); ++i) {
    char buf[params::kValueTextSize];
    EXPECT_GT(store.to_string(i, buf), 0u);
  }
  const auto v = *store.get_int("loop_rate");
  EXPECT_GE(v, 100);
  EXPECT_LE(v, 8000);
  // Still answers normally afterwards (Ctrl-C clears any partial line / escape state).
  term.take();
  const std::string out = type("\x03\rversion\r");
  EXPECT_NE(out.find("0.1.0-test"), std::string::npos);
}

TEST_F(ConsoleCli, RandomTokenLinesGiveOutputOrErrorNeverCrash) {
  Recorder r;
  ASSERT_TRUE(cli.register_command({"status", "", record_cmd, &r}));
  const char* words[] = {"set", "get", "=", "loop_rate", "rate_roll_p", "airmode", "mode_default",
                         "1e40", "-5", "0x7fffffff", "nan", "ON", "help", "tasks", "status", "",
                         "defaults", "version", "99999999999999999999", "angle", "=="};
  std::mt19937 rng(7);
  std::uniform_int_distribution<std::size_t> pick(0, std::size(words) - 1);
  std::uniform_int_distribution<int> len(0, 11);
  for (int i = 0; i < 3000; ++i) {
    std::string line;
    const int n = len(rng);
    for (int k = 0; k < n; ++k) (line += words[pick(rng)]) += ' ';
    term.take();
    cli.execute(line);
    if (!line.empty() && line.find_first_not_of(' ') != std::string::npos) {
      EXPECT_FALSE(term.output.empty()) << "no answer to: " << line;
    }
  }
  const float p = *store.get_float("rate_roll_p");
  EXPECT_TRUE(p >= 0.0f && p <= 1.0f);
}

}  // namespace
