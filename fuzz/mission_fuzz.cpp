// Mission scripts: any text parses to steps or an error naming the line; the steps then fly a
// few hundred updates of the scripted pilot from a resting state (no NaN, no hang).
#include <string>

#include "fuzz/fuzz.hpp"
#include "sitl/mission/mission.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  canopy::sitl::MissionParse p = canopy::sitl::parse_mission(text);
  if (!p.ok()) {
    if (p.error.rfind("line ", 0) != 0) __builtin_trap();   // every error names its line
    return 0;
  }
  canopy::sitl::MissionRunner runner(std::move(p.steps));
  canopy::sitl::RigidState s;
  for (int i = 0; i < 500 && !runner.done(); ++i) {
    s.time_us += 1000;
    const canopy::sitl::Sticks& k = runner.update(s, false);
    if (!(k.throttle >= 0.0 && k.throttle <= 1.0) || !(k.roll >= -1.0 && k.roll <= 1.0)) __builtin_trap();
  }
  return 0;
}
