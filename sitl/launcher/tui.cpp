// `canopy fly`: the ncurses pilot station (keys in docs/sitl.md). Sends sticks to canopy-sim
// over a Unix datagram socket, draws its telemetry (HUD + top-down map) and the firmware CLI
// (canopy-fw --console unix:PATH) in a pane.
#include <curses.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <deque>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "drivers/socketcan/socketcan.hpp"
#include "sitl/launcher/launcher.hpp"
#include "sitl/mission/mission.hpp"

namespace canopy::sitl::launcher {
namespace {

using nlohmann::json;

volatile sig_atomic_t g_quit = 0;
void on_quit(int) { g_quit = 1; }

constexpr double kStickStep = 0.25;        // one key press deflects this much
constexpr double kSpringPerS = 2.5;        // roll/pitch/yaw return to centre at this rate
constexpr double kThrottleStep = 0.05;
constexpr double kSendPeriodS = 0.02;      // 50 Hz stick packets
constexpr std::size_t kTrackMax = 4000;
constexpr std::size_t kCliLines = 200;
constexpr double kMapMetresPerColumn = 0.5;
constexpr std::size_t kTelemetryMaxBytes = 1 << 20;
constexpr int kTelemetrySocketBytes = 4 << 20;

double now_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

sockaddr_un unix_addr(const std::string& path) {
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  std::strncpy(a.sun_path, path.c_str(), sizeof a.sun_path - 1);
  return a;
}

struct Telemetry {
  json j;
  bool have = false;
  double last_s = 0.0;
};

class CliPane {
 public:
  explicit CliPane(std::string path) : path_(std::move(path)) {}
  ~CliPane() {
    if (fd_ >= 0) ::close(fd_);
  }
  void poll() {
    if (fd_ < 0) {
      if (now_s() < next_try_) return;
      next_try_ = now_s() + 0.5;
      fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
      sockaddr_un a = unix_addr(path_);
      if (fd_ >= 0 && ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        ::close(fd_);
        fd_ = -1;
        return;
      }
      ::fcntl(fd_, F_SETFL, O_NONBLOCK);
      add_text("[connected to the firmware CLI]\n");
    }
    char buf[1024];
    for (int guard = 0; guard < 16; ++guard) {
      const ssize_t n = ::read(fd_, buf, sizeof buf);
      if (n > 0) {
        add_text(std::string(buf, static_cast<std::size_t>(n)));
      } else {
        if (n == 0) {
          ::close(fd_);
          fd_ = -1;
          add_text("[firmware CLI closed]\n");
        }
        break;
      }
    }
  }
  void send_line(const std::string& line) {
    if (fd_ < 0) {
      add_text("[not connected]\n");
      return;
    }
    const std::string l = line + "\r\n";
    if (::write(fd_, l.data(), l.size()) < 0) add_text("[write failed]\n");
  }
  const std::deque<std::string>& lines() const { return lines_; }
  const std::string& partial() const { return partial_; }

 private:
  void add_text(const std::string& t) {
    for (char c : t) {
      if (c == '\r') continue;
      if (c == '\n') {
        lines_.push_back(partial_);
        partial_.clear();
        if (lines_.size() > kCliLines) lines_.pop_front();
      } else if (c == '\b' || c == 127) {
        if (!partial_.empty()) partial_.pop_back();
      } else if (c >= 32 && c < 127) {
        partial_ += c;
      }
    }
  }
  std::string path_;
  int fd_ = -1;
  double next_try_ = 0.0;
  std::deque<std::string> lines_;
  std::string partial_;
};

// Tails canopy-fw's --network-log CSV: outputs per second of sim time, the last verdict.
class NetworkTail {
 public:
  explicit NetworkTail(std::string path) : path_(std::move(path)) {}
  ~NetworkTail() {
    if (fd_ >= 0) ::close(fd_);
  }
  bool enabled() const { return !path_.empty(); }
  void poll() {
    if (path_.empty()) return;
    if (fd_ < 0) fd_ = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
    if (fd_ < 0) return;
    char buf[8192];
    for (int guard = 0; guard < 16; ++guard) {
      const ssize_t n = ::read(fd_, buf, sizeof buf);
      if (n <= 0) break;
      partial_.append(buf, static_cast<std::size_t>(n));
    }
    for (std::size_t nl = partial_.find('\n'); nl != std::string::npos; nl = partial_.find('\n')) {
      line(partial_.substr(0, nl));
      partial_.erase(0, nl + 1);
    }
  }
  // One HUD line for sim time t_s.
  std::string describe(double t_s, bool auto_mode) const {
    char text[160];
    if (rows_.empty()) {
      std::snprintf(text, sizeof text, "network: no outputs yet%s", auto_mode ? " (waiting for camera frames)" : " (runs in mode 5 auto)");
      return text;
    }
    int total = 0, ok = 0;
    for (const auto& [t, accepted] : rows_) {
      if (t > t_s - 1.0) {
        ++total;
        ok += accepted ? 1 : 0;
      }
    }
    const bool stale = t_s - last_t_ > kStaleS;
    if (stale) {
      std::snprintf(text, sizeof text, "network: HOLD no output for %.1f s%s", t_s - last_t_, auto_mode ? "" : " (not in auto)");
    } else if (last_result_ != "accepted") {
      std::snprintf(text, sizeof text, "network: HOLD %s (%d outputs/s)", last_result_.c_str(), total);
    } else {
      std::snprintf(text, sizeof text, "network: flying %d/s (%d ok) x %+.3f y %+.3f z %+.3f", total, ok, last_[0], last_[1], last_[2]);
    }
    return text;
  }

 private:
  static constexpr double kStaleS = 0.3;   // canopy-fw auto_max_age_ms default
  void line(const std::string& l) {
    if (l.empty() || l[0] < '0' || l[0] > '9') return;   // header
    std::vector<std::string> f;
    std::size_t start = 0;
    for (std::size_t c = l.find(','); ; c = l.find(',', start)) {
      f.push_back(l.substr(start, c == std::string::npos ? std::string::npos : c - start));
      if (c == std::string::npos) break;
      start = c + 1;
    }
    if (f.size() < 10) return;
    last_t_ = std::strtod(f[0].c_str(), nullptr) * 1e-6;
    for (int i = 0; i < 3; ++i) last_[i] = std::strtod(f[static_cast<std::size_t>(2 + i)].c_str(), nullptr);
    last_result_ = f[9];
    rows_.emplace_back(last_t_, last_result_ == "accepted");
    while (!rows_.empty() && rows_.front().first < last_t_ - 2.0) rows_.pop_front();
  }
  std::string path_;
  int fd_ = -1;
  std::string partial_;
  std::deque<std::pair<double, bool>> rows_;
  double last_t_ = 0.0;
  double last_[3] = {0, 0, 0};
  std::string last_result_;
};

// ASCII borders: readable in any terminal and in tmux captures.
void frame(WINDOW* w) { wborder(w, '|', '|', '-', '-', '+', '+', '+', '+'); }

const char* heading_glyph(double yaw_deg) {
  static const char* g[] = {"^", "/", ">", "\\", "v", "/", "<", "\\"};
  int i = static_cast<int>(std::lround(yaw_deg / 45.0)) % 8;
  if (i < 0) i += 8;
  return g[i];
}

void draw_map(WINDOW* w, const Telemetry& t, const std::deque<std::pair<double, double>>& track) {
  int h = 0, wd = 0;
  getmaxyx(w, h, wd);
  werase(w);
  frame(w);
  mvwprintw(w, 0, 2, " map (north up, %.1f m/col) ", kMapMetresPerColumn);
  if (!t.have) {
    wnoutrefresh(w);
    return;
  }
  const double cn = t.j["pos"][0].get<double>(), ce = t.j["pos"][1].get<double>();
  const double rows_per_m = 1.0 / (2.0 * kMapMetresPerColumn);   // a cell is ~2:1
  auto to_cell = [&](double n, double e, int& row, int& col) {
    col = wd / 2 + static_cast<int>(std::lround((e - ce) / kMapMetresPerColumn));
    row = h / 2 - static_cast<int>(std::lround((n - cn) * rows_per_m));
    return row > 0 && row < h - 1 && col > 0 && col < wd - 1;
  };
  for (const auto& [n, e] : track) {
    int r = 0, c = 0;
    if (to_cell(n, e, r, c)) mvwaddch(w, r, c, '.');
  }
  for (const auto& tr : t.j["trunks"]) {
    const double tn = tr[0].get<double>(), te = tr[1].get<double>(), rad = tr[2].get<double>();
    for (double dn = -rad; dn <= rad; dn += kMapMetresPerColumn * 0.5)
      for (double de = -rad; de <= rad; de += kMapMetresPerColumn * 0.5) {
        if (dn * dn + de * de > rad * rad) continue;
        int r = 0, c = 0;
        if (to_cell(tn + dn, te + de, r, c)) mvwaddch(w, r, c, 'O' | A_BOLD);
      }
    int r = 0, c = 0;
    if (to_cell(tn, te, r, c)) mvwaddch(w, r, c, '#' | A_BOLD);
  }
  int r = 0, c = 0;
  if (to_cell(0, 0, r, c)) mvwaddch(w, r, c, 'H');
  wattron(w, A_REVERSE | A_BOLD);
  mvwaddstr(w, h / 2, wd / 2, heading_glyph(t.j["euler"][2].get<double>()));
  wattroff(w, A_REVERSE | A_BOLD);
  wnoutrefresh(w);
}

void draw_hud(WINDOW* w, const Telemetry& t, const Sticks& s, bool cli_focus, const std::string& bus,
              const NetworkTail& net) {
  werase(w);
  frame(w);
  mvwprintw(w, 0, 2, " canopy fly ");
  int row = 1;
  const int width = getmaxx(w) - 3;
  char text[256];
  auto line = [&](const char* fmt, auto... a) {
    std::snprintf(text, sizeof text, fmt, a...);
    mvwaddnstr(w, row++, 2, text, width);
  };
  if (!t.have) {
    line("waiting for canopy-sim telemetry ...");
  } else {
    const json& j = t.j;
    const double alt = -j["pos"][2].get<double>();
    const double vh = std::hypot(j["vel"][0].get<double>(), j["vel"][1].get<double>());
    line("t %8.2f s   sim speed %s (%.1fx)", j["t"].get<double>(), j["speed"].get<std::string>().c_str(), j["rtf"].get<double>());
    line("attitude  roll %6.1f  pitch %6.1f  yaw %6.1f deg", j["euler"][0].get<double>(), j["euler"][1].get<double>(), j["euler"][2].get<double>());
    line("altitude %6.2f m   climb %5.2f m/s   speed %5.2f m/s", alt, -j["vel"][2].get<double>(), vh);
    line("position N %7.2f  E %7.2f m", j["pos"][0].get<double>(), j["pos"][1].get<double>());
    const int health = j["fc_health"].get<int>();
    line("mode %-8s  %s   failsafe %s", j["mode"].get<std::string>().c_str(), j["armed"].get<bool>() ? "ARMED   " : "disarmed",
         health < 0 ? "?" : health == 0 ? "none" : health == 1 ? "WARNING" : "ERROR");
    line("motors %.2f %.2f %.2f %.2f   battery %.1f V %.1f A", j["motors"][0].get<double>(), j["motors"][1].get<double>(),
         j["motors"][2].get<double>(), j["motors"][3].get<double>(), j["voltage"].get<double>(), j["current"].get<double>());
    line("loop: %.0f RawCommand/s (sim time)   bus load %.1f %%", j["cmd_rate_hz"].get<double>(), 100.0 * j["bus_load"].get<double>());
    line("collisions %d %s", j["collisions"].get<int>(), j.contains("last_collision") ? j["last_collision"].get<std::string>().c_str() : "");
    if (net.enabled()) line("%s", net.describe(j["t"].get<double>(), s.mode == FlightMode::kAuto).c_str());
  }
  row++;
  line("sticks  roll %+.2f pitch %+.2f yaw %+.2f thr %.2f  arm %s", s.roll, s.pitch, s.yaw, s.throttle, s.arm ? "ON" : "off");
  line("%s", bus.c_str());
  row++;
  line("%s", cli_focus ? "[CLI] type a command, Enter sends, Tab/Esc back to flying"
                       : "w/s throttle  a/d yaw  arrows pitch/roll  space centre");
  line("t arm/disarm  1 rate 2 angle 3 althold 4 poshold 5 auto  Tab CLI  q quit");
  wnoutrefresh(w);
}

void draw_cli(WINDOW* w, const CliPane& cli, const std::string& input, bool focus) {
  int h = 0, wd = 0;
  getmaxyx(w, h, wd);
  werase(w);
  frame(w);
  mvwprintw(w, 0, 2, " firmware CLI %s", focus ? "(focused) " : "(Tab to type) ");
  const auto& lines = cli.lines();
  const int rows = h - 3;
  const int start = std::max(0, static_cast<int>(lines.size()) - rows);
  for (int i = 0; i < rows && start + i < static_cast<int>(lines.size()); ++i)
    mvwaddnstr(w, 1 + i, 1, lines[static_cast<std::size_t>(start + i)].c_str(), wd - 2);
  mvwprintw(w, h - 2, 1, "%s", cli.partial().c_str());
  if (focus) {
    wattron(w, A_BOLD);
    mvwprintw(w, h - 2, static_cast<int>(std::min<std::size_t>(cli.partial().size(), 40)) + 1, "%s_", input.c_str());
    wattroff(w, A_BOLD);
  }
  wnoutrefresh(w);
}

}  // namespace

int tui_main(const std::string& pilot_socket, const std::string& console_socket, const std::string& bus,
             ProcessGroup& group, pid_t sim, pid_t fw, const std::string& network_log) {
  NetworkTail net(network_log);
  const std::string my_path = pilot_socket + ".tui";
  const int fd = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  sockaddr_un me = unix_addr(my_path);
  ::unlink(my_path.c_str());
  if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&me), sizeof me) != 0) {
    std::fprintf(stderr, "canopy: cannot create the TUI socket %s: %s\n", my_path.c_str(), std::strerror(errno));
    return 1;
  }
  const int rcvbuf = kTelemetrySocketBytes;
  ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
  const sockaddr_un sim_addr = unix_addr(pilot_socket);
  signal(SIGINT, on_quit);
  signal(SIGTERM, on_quit);
  signal(SIGHUP, on_quit);

  initscr();
  cbreak();
  noecho();
  keypad(stdscr, TRUE);
  nodelay(stdscr, TRUE);
  curs_set(0);
  int rows = 0, cols = 0;
  getmaxyx(stdscr, rows, cols);
  const int hud_w = std::min(cols, 64);
  const int top_h = std::max(14, rows * 3 / 5);
  WINDOW* hud = newwin(top_h, hud_w, 0, 0);
  WINDOW* map = newwin(top_h, std::max(10, cols - hud_w), 0, hud_w);
  WINDOW* cliw = newwin(std::max(5, rows - top_h), cols, top_h, 0);

  Sticks sticks;
  sticks.mode = FlightMode::kAltHold;
  Telemetry tel;
  CliPane cli(console_socket);
  std::deque<std::pair<double, double>> track;
  bool cli_focus = false;
  std::string input;
  double last_send = 0.0, last_frame = now_s();
  std::string exit_reason = "quit";
  while (!g_quit) {
    const double t = now_s();
    const double dt = std::min(0.1, t - last_frame);
    last_frame = t;
    // Springs on roll/pitch/yaw (keyboards have no key-up): repeat keys hold a deflection.
    auto spring = [&](double& v) {
      const double d = kSpringPerS * dt;
      v = std::abs(v) <= d ? 0.0 : v - std::copysign(d, v);
    };
    spring(sticks.roll);
    spring(sticks.pitch);
    spring(sticks.yaw);
    for (int guard = 0; guard < 64; ++guard) {
      const int ch = getch();
      if (ch == ERR) break;
      if (cli_focus) {
        if (ch == '\t' || ch == 27) {
          cli_focus = false;
        } else if (ch == '\n' || ch == KEY_ENTER) {
          cli.send_line(input);
          input.clear();
        } else if (ch == KEY_BACKSPACE || ch == 127 || ch == 8) {
          if (!input.empty()) input.pop_back();
        } else if (ch >= 32 && ch < 127) {
          input += static_cast<char>(ch);
        }
        continue;
      }
      switch (ch) {
        case 'q': g_quit = 1; break;
        case '\t': cli_focus = true; break;
        case 'w': sticks.throttle = std::min(1.0, sticks.throttle + kThrottleStep); break;
        case 's': sticks.throttle = std::max(0.0, sticks.throttle - kThrottleStep); break;
        case 'a': sticks.yaw = std::max(-1.0, sticks.yaw - kStickStep); break;
        case 'd': sticks.yaw = std::min(1.0, sticks.yaw + kStickStep); break;
        case KEY_UP: sticks.pitch = std::max(-1.0, sticks.pitch - kStickStep); break;     // forward: nose down
        case KEY_DOWN: sticks.pitch = std::min(1.0, sticks.pitch + kStickStep); break;
        case KEY_LEFT: sticks.roll = std::max(-1.0, sticks.roll - kStickStep); break;
        case KEY_RIGHT: sticks.roll = std::min(1.0, sticks.roll + kStickStep); break;
        case ' ': sticks.roll = sticks.pitch = sticks.yaw = 0.0; break;
        case 't': sticks.arm = !sticks.arm; break;
        case '1': sticks.mode = FlightMode::kRate; break;
        case '2': sticks.mode = FlightMode::kAngle; break;
        case '3': sticks.mode = FlightMode::kAltHold; break;
        case '4': sticks.mode = FlightMode::kPosHold; break;
        case '5': sticks.mode = FlightMode::kAuto; break;
        default: break;
      }
    }
    if (t - last_send >= kSendPeriodS) {
      const json j = {{"roll", sticks.roll}, {"pitch", sticks.pitch}, {"yaw", sticks.yaw}, {"throttle", sticks.throttle},
                      {"arm", sticks.arm}, {"mode", mode_name(sticks.mode)}};
      const std::string s = j.dump();
      ::sendto(fd, s.data(), s.size(), MSG_DONTWAIT, reinterpret_cast<const sockaddr*>(&sim_addr), sizeof sim_addr);
      last_send = t;
    }
    // Telemetry carries every obstacle (a forest has ~1900 trunks: ~100 KB a datagram).
    static char buf[kTelemetryMaxBytes];
    for (int guard = 0; guard < 64; ++guard) {
      const ssize_t n = ::recv(fd, buf, sizeof buf - 1, 0);
      if (n <= 0) break;
      buf[n] = '\0';
      json j = json::parse(buf, nullptr, false);
      if (j.is_discarded() || !j.is_object() || !j.contains("pos")) continue;
      tel.j = std::move(j);
      tel.have = true;
      tel.last_s = t;
      const double n0 = tel.j["pos"][0].get<double>(), e0 = tel.j["pos"][1].get<double>();
      if (track.empty() || std::hypot(track.back().first - n0, track.back().second - e0) > 0.2) {
        track.emplace_back(n0, e0);
        if (track.size() > kTrackMax) track.pop_front();
      }
    }
    cli.poll();
    net.poll();
    int st = 0;
    if (group.poll(sim, st)) {
      exit_reason = "canopy-sim " + describe_exit(st) + "; see its log";
      break;
    }
    if (group.poll(fw, st)) {
      exit_reason = "canopy-fw " + describe_exit(st) + "; see its log";
      break;
    }
    draw_hud(hud, tel, sticks, cli_focus, bus, net);
    draw_map(map, tel, track);
    draw_cli(cliw, cli, input, cli_focus);
    doupdate();
    timespec ts{0, 15'000'000};
    nanosleep(&ts, nullptr);
  }
  const std::string quit = json{{"quit", true}}.dump();
  ::sendto(fd, quit.data(), quit.size(), MSG_DONTWAIT, reinterpret_cast<const sockaddr*>(&sim_addr), sizeof sim_addr);
  delwin(hud);
  delwin(map);
  delwin(cliw);
  endwin();
  ::close(fd);
  ::unlink(my_path.c_str());
  group.terminate_all();
  std::fprintf(stderr, "canopy: %s; canopy-sim and canopy-fw stopped\n", exit_reason.c_str());
  return exit_reason == "quit" ? 0 : 1;
}

std::string default_ulog_path(std::string& error) {
  const char* kDir = "logs";
  if (::mkdir(kDir, 0755) != 0 && errno != EEXIST) {
    error = std::string("cannot create ") + kDir + "/ for the flight log: " + std::strerror(errno);
    return {};
  }
  const std::time_t now = std::time(nullptr);
  std::tm local{};
  char name[64];
  if (localtime_r(&now, &local) == nullptr || std::strftime(name, sizeof name, "%Y-%m-%d_%H-%M-%S.ulg", &local) == 0) {
    error = "cannot format the local time for the flight log's name";
    return {};
  }
  return std::string(kDir) + "/" + name;
}

namespace {
// After the screen is restored: what canopy-fw's --summary JSON says about the flight.
void report_fw_summary(const std::string& path) {
  json fw = json::object();
  if (!add_fw_summary(path, fw)) {
    std::fprintf(stderr, "canopy: canopy-fw wrote no summary (%s)\n", path.c_str());
    return;
  }
  if (fw.contains("deadline")) {
    std::fprintf(stderr, "canopy: firmware: %llu steps, %llu late (max %llu us)\n",
                 static_cast<unsigned long long>(fw["deadline"].value("steps", uint64_t{0})),
                 static_cast<unsigned long long>(fw["deadline"].value("late_steps", uint64_t{0})),
                 static_cast<unsigned long long>(fw["deadline"].value("max_late_us", uint64_t{0})));
  }
  if (fw.contains("ulog")) {
    const json& u = fw["ulog"];
    const std::string why = u.value("stop_reason", std::string());
    std::fprintf(stderr, "canopy: flight log %s (%llu bytes, %u dropouts%s%s)\n", u.value("file", std::string()).c_str(),
                 static_cast<unsigned long long>(u.value("bytes", uint64_t{0})), u.value("dropouts", 0u),
                 why.empty() ? "" : "; stopped: ", why.c_str());
  }
}
}  // namespace

int fly_command(const FlyOptions& o) {
  std::string err;
  const std::string sim = find_binary("canopy-sim", err);
  // --board: the board's image replaces canopy-fw (board_firmware_argv() below, as canopy run).
  const std::string fw = sim.empty() ? std::string() : o.board.empty() ? find_binary("canopy-fw", err) : o.board;
  if (sim.empty() || fw.empty()) {
    std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    return 2;
  }
  if (!isatty(STDIN_FILENO) || !isatty(STDOUT_FILENO)) {
    std::fprintf(stderr, "canopy: error: `canopy fly` needs a terminal (use `canopy run --script` headless)\n");
    return 2;
  }
  std::string ulog_path;
  if (o.ulog && !o.board.empty()) {
    std::fprintf(stderr, "canopy: --board %s writes no ULog flight log; flying without one\n", o.board.c_str());
  } else if (o.ulog) {
    ulog_path = default_ulog_path(err);
    if (ulog_path.empty()) {
      std::fprintf(stderr, "canopy: error: %s (--no-ulog flies without a log)\n", err.c_str());
      return 2;
    }
  }
  const std::string dir = std::string(std::getenv("TMPDIR") ? std::getenv("TMPDIR") : "/tmp") + "/canopy-fly-" + std::to_string(::getpid());
  ::mkdir(dir.c_str(), 0700);
  const std::string pilot = dir + "/pilot.sock", console = dir + "/fw-cli.sock";
  const std::string bus = o.bus.empty() ? "local:canopy-fly-" + std::to_string(::getpid()) : o.bus;
  socketcan::BusHandle keep;
  {
    auto b = socketcan::open_bus(bus);
    if (!b) {
      std::fprintf(stderr, "canopy: error: %s\n", b.error().what());
      return 2;
    }
    keep = *b;
  }
  ShmCleanup cleanup(bus);   // the local bus and the camera slot, on every path out
  int rc = 1;
  {
    ProcessGroup group;
    AutonomySetup autonomy;
    const std::string net_log = dir + "/network.csv";
    if (!resolve_autonomy(o.autonomy, bus, net_log, autonomy, err)) {
      std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
      return 2;
    }
    if (!autonomy.camera_slot.empty()) cleanup.add_camera_slot(autonomy.camera_slot);
    if (!autonomy.summary.empty()) std::fprintf(stderr, "canopy: %s\n", autonomy.summary.c_str());
    GcsPort gcs;
    if (!gcs.resolve(o.mavlink, err)) {
      std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
      keep.reset();
      return 2;
    }
    std::fprintf(stderr, "canopy: %s\n", gcs.describe().c_str());
    const std::string fw_summary = dir + "/fw-summary.json";
    std::vector<std::string> fargs = {fw, "--bus", bus, "--console", "unix:" + console, "--summary", fw_summary};
    fargs.insert(fargs.end(), gcs.fw_args().begin(), gcs.fw_args().end());
    if (!ulog_path.empty()) fargs.insert(fargs.end(), {"--ulog", ulog_path});
    fargs.insert(fargs.end(), autonomy.fw_args.begin(), autonomy.fw_args.end());
    fargs.insert(fargs.end(), o.fw_args.begin(), o.fw_args.end());
    if (!o.board.empty()) {
      std::vector<std::string> args;
      if (o.board == "matekf405") args = {"--console", "unix:" + console};   // the board's CLI in the pane
      args.insert(args.end(), autonomy.fw_args.begin(), autonomy.fw_args.end());
      args.insert(args.end(), o.fw_args.begin(), o.fw_args.end());
      if (!board_firmware_argv(o.board, bus, dir + "/params.bin", args, fargs, err, fw_summary)) {
        std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
        keep.reset();
        return 2;
      }
      std::fprintf(stderr, "canopy: --board %s: %s\n", o.board.c_str(), fargs[0].c_str());
    }
    const pid_t fw_pid = group.spawn(fargs, dir + "/canopy-fw.log", err);
    std::vector<std::string> sargs = {sim, "--bus", bus, "--pilot", "unix:" + pilot, "--speed", o.speed, "--seed", o.seed,
                                      "--csv", dir + "/track.csv", "--json", dir + "/summary.json"};
    if (!o.airframe.empty()) sargs.insert(sargs.end(), {"--airframe", o.airframe});
    sargs.insert(sargs.end(), autonomy.sim_args.begin(), autonomy.sim_args.end());
    sargs.insert(sargs.end(), o.sim_args.begin(), o.sim_args.end());
    const pid_t sim_pid = fw_pid < 0 ? -1 : group.spawn(sargs, dir + "/canopy-sim.log", err);
    if (fw_pid < 0 || sim_pid < 0) {
      std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    } else {
      std::fprintf(stderr, "canopy: bus %s, logs and track in %s\n", keep->describe(), dir.c_str());
      rc = tui_main(pilot, console, keep->describe(), group, sim_pid, fw_pid, autonomy.model.empty() ? "" : net_log);
      // After the screen is restored: what made a process stop, in its own words.
      for (const char* log : {"/canopy-fw.log", "/canopy-sim.log"}) {
        if (rc == 0) break;
        std::ifstream f(dir + log);
        const std::string why = last_error_line(std::string(std::istreambuf_iterator<char>(f), {}));
        if (!why.empty()) std::fprintf(stderr, "canopy: %s\n", why.c_str());
      }
      report_fw_summary(fw_summary);
    }
  }
  keep.reset();
  std::fprintf(stderr, "canopy: flight logs kept in %s\n", dir.c_str());
  return rc;
}

}  // namespace canopy::sitl::launcher
