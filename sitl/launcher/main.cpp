// canopy: the SITL launcher (`canopy run`, `canopy fly`); see sitl/launcher/launcher.hpp.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "canopy_version.hpp"
#include "sitl/launcher/launcher.hpp"

namespace {

const char* kUsage =
    "usage:\n"
    "  canopy run --script FILE --json OUT [--csv OUT] [--bus vcan0|local:NAME] [--speed max|realtime|N]\n"
    "             [--seed N] [--airframe FILE] [--log-candump FILE] [--ulog FILE] [--quiet] [-- CANOPY-SIM FLAGS...]\n"
    "      fly a mission script headless (format: docs/sitl.md) and write a JSON summary + CSV;\n"
    "      --ulog FILE: canopy-fw's ULog flight log (docs/logging.md)\n"
    "      --board linux-aarch64: fly the aarch64 image (canopy-linux) under qemu-aarch64-static\n"
    "      in place of canopy-fw (docs/boards.md); --board matekf405: the F405 image in\n"
    "      qemu-system-arm -M netduinoplus2, in lockstep through the HIL link (canopy-hil)\n"
    "  canopy fly [--bus vcan0|local:NAME] [--speed realtime|N] [--seed N] [--airframe FILE] [--no-ulog] [-- SIM FLAGS...]\n"
    "      fly from the keyboard in this terminal (keys: docs/sitl.md); the flight log goes to\n"
    "      logs/YYYY-MM-DD_HH-MM-SS.ulg under the current directory unless --no-ulog;\n"
    "      --board linux-aarch64|matekf405 as for canopy run, no flight log (matekf405: the board's\n"
    "      own CLI in the pane, over the HIL link; linux-aarch64: no CLI pane)\n"
    "  autonomy (run and fly): [--autonomous] [--env forest|hill-forest|understorey|mountain|plain] [--env-seed S] [--model FILE]\n"
    "                          [--camera-rate HZ]\n"
    "      any of them: canopy-sim renders the camera (20 Hz unless --camera-rate) in that world\n"
    "      (default forest) and canopy-fw runs the int8 model (default\n"
    "      nn/models/f405_forest_int8.mtrl, else f405_synthetic_int8.mtrl) in autonomous mode\n"
    "      (mission `mode auto`, TUI key 5)\n"
    "  --fw-arg ARG (run, fly, sitl; repeatable): one more canopy-fw flag, e.g. --fw-arg --cpu-scale=20\n"
    "  --mavlink off|udp:BIND_PORT[:HOST:PORT] (run, fly, sitl): canopy-fw's ground-station port\n"
    "      (default udp:14580:127.0.0.1:14550; skipped with a message when another vehicle has it)\n"
    "  canopy sitl [--bus B] [--speed realtime|N] [--seed N] [--airframe FILE] [-- SIM FLAGS...]\n"
    "      a headless vehicle for ground stations (docs/mavlink.md): no mission, no TUI, until Ctrl-C\n"
    "  canopy collect ARGS...    runs canopy-collect (sitl/collect) with ARGS\n"
    "  canopy evaluate ARGS...   runs canopy-evaluate (sitl/evaluate) with ARGS\n"
    "  canopy log info|csv|plot FILE ...   reads a .ulg flight log (canopy-log, sitl/log; docs/logging.md)\n";

int usage_error(const std::string& msg) {
  std::fprintf(stderr, "canopy: error: %s\n%s", msg.c_str(), kUsage);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "canopy", nullptr); rc >= 0) return rc;
  using namespace canopy::sitl::launcher;
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    std::fputs(kUsage, argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string cmd = argv[1];
  if (cmd == "collect" || cmd == "evaluate" || cmd == "log") {
    const std::vector<std::string> args(argv + 2, argv + argc);
    return exec_tool("canopy-" + cmd, "sitl/" + cmd, args);
  }
  if (cmd != "run" && cmd != "fly" && cmd != "sitl")
    return usage_error("unknown command '" + cmd + "' (run, fly, sitl, collect, evaluate, log)");
  RunOptions r;
  FlyOptions f;
  SitlOptions h;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--") {
      for (++i; i < argc; ++i) (cmd == "run" ? r.sim_args : cmd == "fly" ? f.sim_args : h.sim_args).push_back(argv[i]);
      break;
    }
    if (a == "--quiet" && cmd == "run") {
      r.quiet = true;
      continue;
    }
    if (a == "--help" || a == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (a == "--no-ulog" && cmd == "fly") {
      f.ulog = false;
      continue;
    }
    if (a == "--autonomous" && cmd != "sitl") {
      r.autonomy.autonomous = f.autonomy.autonomous = true;
      continue;
    }
    if (i + 1 >= argc) return usage_error(a + " needs a value");
    const std::string v = argv[++i];
    if (a == "--bus") {
      r.bus = f.bus = h.bus = v;
    } else if (a == "--speed") {
      r.speed = f.speed = h.speed = v;
    } else if (a == "--seed") {
      r.seed = f.seed = h.seed = v;
    } else if (a == "--airframe") {
      r.airframe = f.airframe = h.airframe = v;
    } else if (a == "--fw-arg") {
      r.fw_args.push_back(v);
      f.fw_args.push_back(v);
      h.fw_args.push_back(v);
    } else if (a == "--mavlink") {
      r.mavlink = f.mavlink = h.mavlink = v;
    } else if (cmd == "sitl") {
      return usage_error("unknown flag '" + a + "' for canopy sitl");
    } else if (a == "--env") {
      r.autonomy.env = f.autonomy.env = v;
    } else if (a == "--env-seed") {
      r.autonomy.env_seed = f.autonomy.env_seed = v;
    } else if (a == "--camera-rate") {
      char* end = nullptr;
      const long hz = std::strtol(v.c_str(), &end, 10);
      if (v.empty() || *end != '\0' || hz < 1 || hz > kMaxCameraRateHz)
        return usage_error("--camera-rate '" + v + "': expected an integer in [1, 1000] (frames per simulated second)");
      r.autonomy.camera_rate_hz = f.autonomy.camera_rate_hz = static_cast<int>(hz);
    } else if (a == "--model") {
      r.autonomy.model = f.autonomy.model = v;
    } else if (cmd == "run" && a == "--script") {
      r.script = v;
    } else if (cmd == "run" && a == "--json") {
      r.json = v;
    } else if (cmd == "run" && a == "--ulog") {
      r.ulog = v;
    } else if (a == "--board") {
      r.board = f.board = v;
    } else if (cmd == "run" && a == "--csv") {
      r.csv = v;
    } else if (cmd == "run" && a == "--log-candump") {
      r.candump = v;
    } else {
      return usage_error("unknown flag '" + a + "' for canopy " + cmd);
    }
  }
  if (cmd == "run") {
    if (r.script.empty()) return usage_error("canopy run needs --script FILE");
    if (r.json.empty()) return usage_error("canopy run needs --json OUT");
    return run_command(r);
  }
  if (cmd == "sitl") return sitl_command(h);
  return fly_command(f);
}
