#include "firmware/console/console.hpp"

#include <cstdint>
#include <cstdio>

namespace canopy::console {
namespace {

constexpr char kEol[] = "\r\n";
constexpr char kBackspace = 0x08;
constexpr char kDelete = 0x7F;
constexpr char kCtrlC = 0x03;
constexpr char kEscape = 0x1B;
constexpr char kFirstPrintable = 0x20;
constexpr char kLastPrintable = 0x7E;
constexpr char kCsiFinalFirst = 0x40;   // '@'
constexpr char kCsiFinalLast = 0x7E;    // '~'
constexpr std::size_t kParamTextSize = 96;
constexpr std::size_t kTruncationMarkLength = 3;  // "..."

char lower(char c) { return (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c; }

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (lower(a[i]) != lower(b[i])) return false;
  }
  return true;
}

bool contains(std::string_view hay, std::string_view needle) {
  return hay.find(needle) != std::string_view::npos;
}

bool name_char_ok(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
         c == '-';
}

int clip(std::string_view s, std::size_t max) {
  return static_cast<int>(s.size() > max ? max : s.size());
}

constexpr std::size_t kShownTokenLength = 40;  // echo at most this much of a bad token

struct Builtin {
  const char* name;
  const char* help;
};
constexpr Builtin kBuiltins[] = {
    {"help", "list commands"},
    {"version", "firmware version"},
    {"get", "get [name]: show parameters (all, exact name, or names containing it)"},
    {"set", "set <name> = <value>: change a parameter (not saved until save)"},
    {"save", "write parameters to storage"},
    {"defaults", "defaults [nosave]: reset parameters to defaults and save"},
    {"tasks", "tasks [reset]: scheduler task statistics"},
};

}  // namespace

const char* to_string(Error e) {
  switch (e) {
    case Error::kTableFull: return "command table full";
    case Error::kBadName: return "command name empty, too long or not [a-z0-9_-]";
    case Error::kDuplicateName: return "command name already used";
    case Error::kNoHandler: return "command needs a handler or a row handler (one of them)";
  }
  return "?";
}

// ---- Output ---------------------------------------------------------------------------------

void Output::write(std::string_view text) { sink_->write(std::span<const char>(text.data(), text.size())); }

void Output::vprint(const char* fmt, va_list ap) {
  char buf[kOutputBufferSize];
  const int n = std::vsnprintf(buf, sizeof buf, fmt, ap);
  if (n < 0) {
    truncations_.bump();
    return;
  }
  auto len = static_cast<std::size_t>(n);
  if (len >= sizeof buf) {
    truncations_.bump();
    len = sizeof buf - 1;
    for (std::size_t i = 0; i < kTruncationMarkLength; ++i) buf[len - 1 - i] = '.';
  }
  write(std::string_view(buf, len));
}

void Output::print(const char* fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  vprint(fmt, ap);
  va_end(ap);
}

void Output::println(const char* fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  vprint(fmt, ap);
  va_end(ap);
  write(kEol);
}

void Output::error(const char* fmt, ...) {
  errors_.bump();
  write("error: ");
  va_list ap;
  va_start(ap, fmt);
  vprint(fmt, ap);
  va_end(ap);
  write(kEol);
}

// ---- registration ---------------------------------------------------------------------------

Cli::Cli(hal::Console& console, const Config& config)
    : console_(&console), config_(config), out_(console) {}

Status<Error> Cli::register_command(const Command& c) {
  if ((c.handler == nullptr) == (c.rows == nullptr)) return unexpected(Error::kNoHandler);
  if (c.name == nullptr) return unexpected(Error::kBadName);
  std::size_t n = 0;
  while (n <= kMaxCommandName && c.name[n] != '\0') {
    if (!name_char_ok(c.name[n])) return unexpected(Error::kBadName);
    ++n;
  }
  if (n == 0 || n > kMaxCommandName) return unexpected(Error::kBadName);
  const std::string_view name(c.name, n);
  for (const Builtin& b : kBuiltins) {
    if (iequals(name, b.name)) return unexpected(Error::kDuplicateName);
  }
  if (find(name) != nullptr) return unexpected(Error::kDuplicateName);
  if (count_ >= kMaxCommands) return unexpected(Error::kTableFull);
  commands_[count_++] = c;
  return {};
}

const Command* Cli::find(std::string_view name) const {
  for (std::size_t i = 0; i < count_; ++i) {
    if (iequals(name, commands_[i].name)) return &commands_[i];
  }
  return nullptr;
}

// ---- input ----------------------------------------------------------------------------------

void Cli::greet() {
  out_.println("Canopy CLI %s, type 'help'", config_.version);
  prompt();
}

void Cli::prompt() { out_.write(config_.prompt); }

void Cli::echo(std::string_view s) {
  if (config_.echo) out_.write(s);
}

std::size_t Cli::poll() {
  if (busy()) {
    continue_listing(kRowsPerPoll);
    return 0;
  }
  // One byte at a time and one line per poll, so a job runs at most one command, and the bytes
  // after it stay in the console for the next job (after the listing it started, if any).
  const uint32_t before = lines_.value;
  for (std::size_t i = 0; i < kMaxBytesPerPoll && lines_.value == before; ++i) {
    char c = 0;
    if (console_->read(std::span<char>(&c, 1)) == 0) break;
    feed(c);
  }
  if (busy()) continue_listing(kRowsPerPoll);   // a line just started one: its first row now
  return lines_.value - before;
}

void Cli::scheduler_task(void* cli, const scheduler::TaskTick&) { static_cast<Cli*>(cli)->poll(); }

void Cli::feed(char c) {
  // Terminal escape sequences (arrow keys etc.) are skipped, not treated as garbage.
  if (esc_ != Esc::kNone) {
    ++esc_len_;
    if (esc_ == Esc::kEsc) {
      esc_ = (c == '[') ? Esc::kCsi : Esc::kNone;
    } else if ((c >= kCsiFinalFirst && c <= kCsiFinalLast) || esc_len_ > kMaxEscapeLength) {
      esc_ = Esc::kNone;
    }
    return;
  }
  const bool was_cr = last_was_cr_;
  last_was_cr_ = (c == '\r');
  if (c == '\n' && was_cr) return;  // CR LF is one line end
  if (c == '\r' || c == '\n') {
    end_of_line();
    return;
  }
  if (c == kEscape) {
    esc_ = Esc::kEsc;
    esc_len_ = 0;
    return;
  }
  if (c == kBackspace || c == kDelete) {
    if (len_ > 0 && !overflow_) {
      --len_;
      echo("\b \b");
    }
    return;
  }
  if (c == kCtrlC) {
    len_ = 0;
    overflow_ = false;
    have_bad_byte_ = false;
    echo("^C\r\n");
    prompt();
    return;
  }
  if (c == '\t') c = ' ';
  if (c < kFirstPrintable || c > kLastPrintable) {  // includes bytes >= 0x80 (char signed or not)
    if (!have_bad_byte_) {
      have_bad_byte_ = true;
      bad_byte_ = static_cast<uint8_t>(c);
      bad_column_ = len_ + 1;
    }
    return;
  }
  if (len_ >= kLineCapacity) {
    overflow_ = true;
    return;
  }
  line_[len_++] = c;
  echo(std::string_view(&c, 1));
}

void Cli::end_of_line() {
  echo(kEol);
  lines_.bump();
  if (overflow_) {
    out_.error("line too long (more than %u characters), ignored", static_cast<unsigned>(kLineCapacity));
  } else if (have_bad_byte_) {
    out_.error("non-printable byte 0x%02X at column %u, line ignored", static_cast<unsigned>(bad_byte_),
               static_cast<unsigned>(bad_column_));
  } else {
    if (busy()) continue_listing(SIZE_MAX);   // a line fed (feed()) before the last listing ended
    dispatch(std::string_view(line_, len_));
  }
  len_ = 0;
  overflow_ = false;
  have_bad_byte_ = false;
  if (busy()) {
    prompt_owed_ = true;   // after the listing's last row (continue_listing())
  } else {
    prompt();
  }
}

// ---- listings -------------------------------------------------------------------------------

namespace {
constexpr std::size_t kBuiltinCount = sizeof kBuiltins / sizeof kBuiltins[0];
}  // namespace

void Cli::start_listing(Listing l) {
  listing_ = l;
  next_row_ = 0;
  if (l == Listing::kParamsMatching) {
    skip_to_match();
    if (next_row_ >= listing_rows()) {
      listing_ = Listing::kNone;
      out_.error("unknown parameter '%.*s'", clip(std::string_view(match_, match_len_), kShownTokenLength), match_);
    }
  }
}

std::size_t Cli::listing_rows() const {
  switch (listing_) {
    case Listing::kNone: return 0;
    case Listing::kHelp: return kBuiltinCount + count_;
    case Listing::kParams:
    case Listing::kParamsMatching: return params_ != nullptr ? params_->size() : 0;
    case Listing::kParamDetail: {
      const char* d = params_ != nullptr ? params_->def(detail_index_).description : nullptr;
      return d != nullptr && d[0] != '\0' ? 3 : 2;
    }
    case Listing::kTasks: return scheduler_ != nullptr ? scheduler_->table_rows() : 0;
    case Listing::kCommand:   // known a row ahead
      return command_more_ && next_row_ < kMaxCommandRows ? next_row_ + 1 : next_row_;
  }
  return 0;
}

// Names only, no formatting: bounded by the store's size.
void Cli::skip_to_match() {
  const std::string_view part(match_, match_len_);
  while (next_row_ < listing_rows() && !contains(params_->def(next_row_).name, part)) ++next_row_;
}

void Cli::listing_row() {
  const std::size_t r = next_row_++;
  switch (listing_) {
    case Listing::kNone: return;
    case Listing::kHelp: {
      const bool builtin = r < kBuiltinCount;
      out_.println("%-10s %s", builtin ? kBuiltins[r].name : commands_[r - kBuiltinCount].name,
                   builtin ? kBuiltins[r].help : commands_[r - kBuiltinCount].help);
      return;
    }
    case Listing::kParams: return print_param_line(r, 0);
    case Listing::kParamDetail: return print_param_line(detail_index_, r);
    case Listing::kParamsMatching:
      print_param_line(r, 0);
      return skip_to_match();
    case Listing::kCommand:
      command_more_ = listing_command_->rows(listing_command_->ctx, r, out_);
      return;
    case Listing::kTasks: {
      char row[scheduler::kRowBufferSize];
      const std::size_t n = scheduler_->format_row(r, row);
      out_.write(std::string_view(row, n));
      out_.write(kEol);
      return;
    }
  }
}

void Cli::continue_listing(std::size_t rows) {
  for (std::size_t k = 0; k < rows && next_row_ < listing_rows(); ++k) listing_row();
  if (next_row_ < listing_rows()) return;
  listing_ = Listing::kNone;
  if (prompt_owed_) {
    prompt_owed_ = false;
    prompt();
  }
}

// ---- dispatch -------------------------------------------------------------------------------

void Cli::execute(std::string_view line) {
  if (busy()) {   // a listing from poll() still running: finish it first, as a terminal would see
    continue_listing(SIZE_MAX);
  }
  dispatch(line);
  if (busy()) continue_listing(SIZE_MAX);   // bounded by the listing's rows
}

void Cli::dispatch(std::string_view line) {
  if (line.size() > kLineCapacity) {
    out_.error("line too long (more than %u characters), ignored", static_cast<unsigned>(kLineCapacity));
    return;
  }
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (c != '\t' && (c < kFirstPrintable || c > kLastPrintable)) {
      out_.error("non-printable byte 0x%02X at column %u, line ignored",
                 static_cast<unsigned>(static_cast<uint8_t>(c)), static_cast<unsigned>(i + 1));
      return;
    }
  }
  // Tokenise: whitespace separates, '=' is always a token of its own.
  std::string_view tokens[kMaxArgs + 1];
  std::size_t count = 0;
  std::size_t i = 0;
  while (i < line.size()) {
    if (line[i] == ' ' || line[i] == '\t') {
      ++i;
      continue;
    }
    std::size_t j = i;
    if (line[i] == '=') {
      j = i + 1;
    } else {
      while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '=') ++j;
    }
    if (count == kMaxArgs + 1) {
      out_.error("too many arguments (at most %u)", static_cast<unsigned>(kMaxArgs));
      return;
    }
    tokens[count++] = line.substr(i, j - i);
    i = j;
  }
  if (count == 0) return;  // empty line
  const std::string_view name = tokens[0];
  const Args args(tokens + 1, count - 1);
  if (iequals(name, "help")) return cmd_help(args);
  if (iequals(name, "version")) return cmd_version(args);
  if (iequals(name, "get")) return cmd_get(args);
  if (iequals(name, "set")) return cmd_set(args);
  if (iequals(name, "save")) return cmd_save(args);
  if (iequals(name, "defaults")) return cmd_defaults(args);
  if (iequals(name, "tasks")) return cmd_tasks(args);
  if (const Command* c = find(name)) {
    if (c->rows == nullptr) return c->handler(c->ctx, args, out_);
    if (!args.empty()) return out_.error("%s takes no arguments", c->name);
    listing_command_ = c;
    command_more_ = true;
    return start_listing(Listing::kCommand);
  }
  out_.error("unknown command '%.*s', type 'help'", clip(name, kShownTokenLength), name.data());
}

bool Cli::writes_allowed(const char* what) {
  if (guard_ == nullptr) return true;
  const char* reason = guard_(guard_ctx_);
  if (reason == nullptr) return true;
  out_.error("%s refused: %s", what, reason);
  return false;
}

// ---- built-ins ------------------------------------------------------------------------------

void Cli::cmd_help(Args) { start_listing(Listing::kHelp); }

void Cli::cmd_version(Args) { out_.println("# Canopy %s", config_.version); }

void Cli::print_param_line(std::size_t index, std::size_t line) {
  const params::ParamDef& d = params_->def(index);
  if (line == 0) {
    char value[params::kValueTextSize];
    params_->to_string(index, value);
    out_.println("%s = %s", d.name, value);
  } else if (line == 1) {
    char def[params::kValueTextSize];
    char range[kParamTextSize];
    params_->default_to_string(index, def);
    params_->range_to_string(index, range);
    out_.println("  %s, default %s, allowed %s", params::to_string(d.type), def, range);
  } else if (d.description != nullptr && d.description[0] != '\0') {
    out_.println("  %s", d.description);
  }
}

void Cli::cmd_get(Args args) {
  if (params_ == nullptr) return out_.error("get: no parameter store attached");
  if (args.size() > 1) return out_.error("usage: get [name]");
  if (args.empty()) return start_listing(Listing::kParams);
  const std::string_view name = args[0];
  if (auto idx = params_->index_of(name)) {   // value; type, default, range; description
    detail_index_ = *idx;
    return start_listing(Listing::kParamDetail);
  }
  // A part longer than any parameter's name matches none.
  if (name.size() > params::kMaxNameLength) {
    return out_.error("unknown parameter '%.*s'", clip(name, kShownTokenLength), name.data());
  }
  match_len_ = name.size();
  for (std::size_t i = 0; i < match_len_; ++i) match_[i] = name[i];
  start_listing(Listing::kParamsMatching);
}

void Cli::cmd_set(Args args) {
  if (params_ == nullptr) return out_.error("set: no parameter store attached");
  std::string_view name;
  std::string_view value;
  if (args.size() == 3 && args[1] == "=") {
    name = args[0];
    value = args[2];
  } else if (args.size() == 2 && args[1] != "=") {
    name = args[0];
    value = args[1];
  } else if (args.size() >= 1 && args.size() <= 2) {
    return out_.error("set %.*s: missing value (usage: set <name> = <value>)",
                      clip(args[0], kShownTokenLength), args[0].data());
  } else {
    return out_.error("usage: set <name> = <value>");
  }
  if (name == "=") return out_.error("usage: set <name> = <value>");
  if (!writes_allowed("set")) return;
  if (auto r = params_->from_string(name, value); !r) {
    char msg[kOutputBufferSize];
    params_->explain(r.error(), name, value, msg);
    return out_.error("%s", msg);
  }
  const auto idx = params_->index_of(name);
  print_param_line(*idx, 0);
}

void Cli::cmd_save(Args args) {
  if (!args.empty()) return out_.error("usage: save");
  if (params_ == nullptr) return out_.error("save: no parameter store attached");
  if (storage_ == nullptr) return out_.error("save: no storage attached");
  if (!writes_allowed("save")) return;
  if (auto r = params_->save(*storage_); !r) {
    return out_.error("save failed: %s", params::to_string(r.error()));
  }
  out_.println("saved %u parameters (%u bytes)", static_cast<unsigned>(params_->size()),
               static_cast<unsigned>(params_->image_bytes()));
}

void Cli::cmd_defaults(Args args) {
  const bool nosave = args.size() == 1 && iequals(args[0], "nosave");
  if (args.size() > 1 || (args.size() == 1 && !nosave)) return out_.error("usage: defaults [nosave]");
  if (params_ == nullptr) return out_.error("defaults: no parameter store attached");
  if (!writes_allowed("defaults")) return;
  params_->reset_to_defaults();
  if (nosave) {
    out_.println("parameters reset to defaults (not saved)");
    return;
  }
  if (storage_ == nullptr) return out_.error("defaults: reset done, but no storage attached to save");
  if (auto r = params_->save(*storage_); !r) {
    return out_.error("defaults: reset done, save failed: %s", params::to_string(r.error()));
  }
  out_.println("parameters reset to defaults and saved");
}

void Cli::cmd_tasks(Args args) {
  const bool reset = args.size() == 1 && iequals(args[0], "reset");
  if (args.size() > 1 || (args.size() == 1 && !reset)) return out_.error("usage: tasks [reset]");
  if (scheduler_ == nullptr) return out_.error("tasks: no scheduler attached");
  if (reset) {
    scheduler_->reset_stats();
    out_.println("task statistics reset");
    return;
  }
  start_listing(Listing::kTasks);
}

}  // namespace canopy::console
