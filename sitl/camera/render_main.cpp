// canopy-render: renders one camera frame of a procedural world to a PPM file (for inspection
// and docs). Usage: canopy-render --env forest|hill-forest|understorey|mountain|plain [--seed S] [--size WxH]
//   [--north N] [--east E] [--agl H] [--yaw DEG] [--pitch DEG] [--hfov DEG] --out FILE.ppm
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "canopy_version.hpp"
#include "sitl/camera/camera.hpp"

namespace {

constexpr const char* kUsage =
    "usage: canopy-render --env forest|hill-forest|understorey|mountain|plain [--seed S] [--size WxH]\n"
    "         [--north N] [--east E] [--agl H] [--yaw DEG] [--pitch DEG] [--hfov DEG] --out FILE.ppm\n";

int fail(const std::string& msg) {
  std::fprintf(stderr, "canopy-render: %s\n", msg.c_str());
  return 2;
}

bool parse_double(const std::string& s, double& out) {
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return !s.empty() && end && *end == '\0' && std::isfinite(out);
}

}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "canopy-render", kUsage); rc >= 0) return rc;
  using namespace canopy::sitl;
  std::string env_name, out;
  double seed = 1, north = 0, east = 0, agl = 2.0, yaw = 0, pitch_body = 0;
  camera::CameraConfig cfg;
  cfg.width = 224;
  cfg.height = 224;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) return fail(a + " needs a value");
    const std::string v = argv[++i];
    double x = 0;
    if (a == "--env") {
      env_name = v;
    } else if (a == "--out") {
      out = v;
    } else if (a == "--size") {
      int w = 0, h = 0;
      char tail = 0;
      if (std::sscanf(v.c_str(), "%dx%d%c", &w, &h, &tail) != 2) return fail("--size '" + v + "' is not WxH");
      cfg.width = w;
      cfg.height = h;
    } else if (!parse_double(v, x)) {
      return fail(a + " '" + v + "' is not a number");
    } else if (a == "--seed") {
      seed = x;
    } else if (a == "--north") {
      north = x;
    } else if (a == "--east") {
      east = x;
    } else if (a == "--agl") {
      agl = x;
    } else if (a == "--yaw") {
      yaw = x;
    } else if (a == "--pitch") {
      pitch_body = x;
    } else if (a == "--hfov") {
      cfg.hfov_deg = x;
    } else {
      return fail("unknown option " + a);
    }
  }
  const auto kind = env::parse_kind(env_name);
  if (!kind) return fail("--env '" + env_name + "' is not " + env::kKindNames);
  if (out.empty()) return fail("--out FILE.ppm is required");
  if (auto err = camera::validate(cfg)) return fail(*err);
  if (seed < 0) return fail("--seed must be >= 0");
  const env::Environment w = env::Environment::generate(*kind, static_cast<uint64_t>(seed));
  const camera::Camera cam(cfg);
  std::vector<uint8_t> frame(cam.frame_bytes());
  const Eigen::Vector3d p(north, east, -(w.ground_height(north, east) + agl));
  const double d2r = 3.14159265358979323846 / 180.0;
  const Eigen::Quaterniond q = Eigen::AngleAxisd(yaw * d2r, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(pitch_body * d2r, Eigen::Vector3d::UnitY());
  cam.render(w, p, q, frame);
  if (auto err = camera::write_ppm(out, cfg.width, cfg.height, frame)) return fail(*err);
  std::printf("%s: %s seed %.0f at N %.1f E %.1f %.1f m AGL yaw %.0f deg, %dx%d\n", out.c_str(),
              env::kind_name(*kind), seed, north, east, agl, yaw, cfg.width, cfg.height);
  return 0;
}
