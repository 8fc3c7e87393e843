// HIL serial link: the board's Sample parser on any byte stream (resync, checksum, tag, mode),
// and the host's Motors decoder on every frame-sized window.
#include "drivers/hil/hil.hpp"
#include "fuzz/fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  canopy::hil::SampleParser parser;
  for (std::size_t i = 0; i < size; ++i) {
    if (parser.push(data[i])) {
      const canopy::hil::Sample& s = parser.sample();
      if (s.sticks.mode > canopy::hal::ModeSwitch::kAutonomous) __builtin_trap();
    }
  }
  for (std::size_t i = 0; i + canopy::hil::kMotorsBytes <= size; i += canopy::hil::kMotorsBytes) {
    canopy::hil::Motors m;
    (void)canopy::hil::decode(std::span<const uint8_t, canopy::hil::kMotorsBytes>(data + i, canopy::hil::kMotorsBytes), m);
  }
  return 0;
}
