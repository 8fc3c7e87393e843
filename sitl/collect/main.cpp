// canopy-collect: expert-pilot dataset collection in procedural worlds (see collect.hpp and
// docs/results.md). Exit status: 0 done, 1 I/O failure, 2 bad arguments.
#include <unistd.h>

#include <cstdio>
#include <string>
#include <vector>

#include "canopy_version.hpp"
#include "sitl/collect/collect.hpp"

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "canopy-collect", nullptr); rc >= 0) return rc;
  using namespace canopy::sitl;
  std::vector<std::string> args(argv + 1, argv + argc);
  const collect::ParseResult parsed = collect::parse_args(args);
  if (parsed.help) {
    std::fputs(collect::usage(), stdout);
    return 0;
  }
  if (!parsed.options) {
    std::fprintf(stderr, "canopy-collect: %s\n%s", parsed.error.c_str(), collect::usage());
    return 2;
  }
  const collect::Options& o = *parsed.options;
  const long frames = static_cast<long>(o.minutes * 60.0 * o.fps / o.flights + 0.5) * o.flights;
  if (!o.quiet && !o.relabel.empty()) {
    std::printf("canopy-collect: relabelling the poses of %zu folder(s) with the expert's advice, %dx%d (%s) into %s\n",
                o.relabel.size(), o.width, o.height, o.layout == collect::Layout::kPacked ? "packed" : "ppm", o.out.c_str());
    std::fflush(stdout);
  } else if (!o.quiet) {
    std::printf("canopy-collect: %s, world seed%s %llu%s, %d flight(s), %.2f min at %g fps -> %ld frames %dx%d (%s) into %s\n",
                env::kind_name(o.kind), o.flights > 1 ? "s" : "", static_cast<unsigned long long>(o.seed),
                o.flights > 1 ? ("..+" + std::to_string(o.flights - 1)).c_str() : "", o.flights, o.minutes, o.fps,
                frames, o.width, o.height, o.layout == collect::Layout::kPacked ? "packed" : "ppm", o.out.c_str());
    std::fflush(stdout);
  }
  const bool tty = isatty(2) != 0;
  int last_shown = -1;
  auto progress = [&](double frac, int done) {
    if (o.quiet) return;
    const int pct = static_cast<int>(frac * 100.0);
    const int step = tty ? 1 : 10;   // a log file gets a line every 10 %
    if (pct / step == last_shown / step && pct != 100) return;
    if (pct == last_shown) return;
    last_shown = pct;
    constexpr int kWidth = 30;
    const int fill = static_cast<int>(frac * kWidth);
    std::string bar(static_cast<std::size_t>(fill), '#');
    bar.append(static_cast<std::size_t>(kWidth - fill), '-');
    if (o.relabel.empty()) {
      std::fprintf(stderr, "%scollect [%s] %3d%%  %d/%ld frames%s", tty ? "\r" : "", bar.c_str(), pct, done, frames,
                   tty ? "" : "\n");
    } else {
      std::fprintf(stderr, "%srelabel [%s] %3d%%  %d frames%s", tty ? "\r" : "", bar.c_str(), pct, done, tty ? "" : "\n");
    }
    std::fflush(stderr);
  };
  collect::Summary s;
  if (auto err = collect::collect(o, s, progress)) {
    if (tty && !o.quiet) std::fputc('\n', stderr);
    std::fprintf(stderr, "canopy-collect: %s\n", err->c_str());
    return 1;
  }
  if (tty && !o.quiet) std::fputc('\n', stderr);
  if (!o.quiet && !o.relabel.empty()) {
    std::printf("canopy-collect: %d relabelled frames, %d advised to stop and turn, min clearance %.2f m, %.2f s wall, "
                "render %.3f ms CPU/frame\n",
                s.labelled, s.turn_on_spot, s.min_clearance_m, s.wall_s, 1e3 * s.render_s / (s.frames > 0 ? s.frames : 1));
  } else if (!o.quiet) {
    std::printf("canopy-collect: %d labelled frames (%d rendered), %.1f m flown, min clearance %.2f m, %d refused moves, "
                "%.2f s wall, %.2f s CPU (%.0f frames per CPU second, render %.3f ms CPU/frame)\n",
                s.labelled, s.frames, s.distance_m, s.min_clearance_m, s.refused_moves, s.wall_s, s.cpu_s,
                s.frames / (s.cpu_s > 0 ? s.cpu_s : 1), 1e3 * s.render_s / (s.frames > 0 ? s.frames : 1));
  }
  return 0;
}
