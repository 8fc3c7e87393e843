// Airframe JSON: every input is a config or a ConfigError; anything else thrown (a JSON library
// error, a range the validator missed that makes the rigid body throw) escapes and is a crash.
#include <string>

#include "fuzz/fuzz.hpp"
#include "sitl/airframe/airframe.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const canopy::sitl::AirframeConfig c = canopy::sitl::parse_airframe_json(text);
    canopy::sitl::validate(c);   // what it accepted is within range again
  } catch (const canopy::sitl::ConfigError&) {
  }
  return 0;
}
