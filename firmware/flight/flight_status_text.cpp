// flight: status_texts() (see flight.hpp).
#include <cstdio>

#include "firmware/flight/flight.hpp"

namespace canopy::flight {
namespace {
constexpr uint8_t kFailsafeBits = 8;   // VehicleStatus::failsafe_flags is a uint8_t
}  // namespace

void status_texts(const topics::VehicleStatus* prev, const topics::VehicleStatus& now, StatusTextFn fn, void* ctx) {
  char text[kStatusTextChars];
  if (prev == nullptr || now.arming_state != prev->arming_state) {
    std::snprintf(text, sizeof text, "arming: %s", vehicle::to_string(static_cast<vehicle::ArmState>(now.arming_state)));
    fn(ctx, false, text);
  }
  if (prev == nullptr || now.nav_state != prev->nav_state) {
    std::snprintf(text, sizeof text, "mode: %s", vehicle::to_string(static_cast<vehicle::Mode>(now.nav_state)));
    fn(ctx, false, text);
  }
  if (prev == nullptr) return;
  for (uint8_t i = 0; i < kFailsafeBits; ++i) {
    const auto bit = static_cast<uint8_t>(1u << i);
    if ((now.failsafe_flags & bit) == (prev->failsafe_flags & bit)) continue;
    const bool raised = (now.failsafe_flags & bit) != 0;
    std::snprintf(text, sizeof text, "failsafe %s: %s", vehicle::to_string(static_cast<vehicle::Failsafe>(i)),
                  raised ? "active" : "cleared");
    fn(ctx, raised, text);
  }
  if (now.failsafe_action != prev->failsafe_action) {
    std::snprintf(text, sizeof text, "failsafe action: %s",
                  vehicle::to_string(static_cast<vehicle::FailsafeAction>(now.failsafe_action)));
    fn(ctx, true, text);
  }
}

void StatusTexts::update(const topics::Hub& hub, StatusTextFn fn, void* ctx) {
  const topics::Topic<topics::VehicleStatus>& topic = hub.get<topics::VehicleStatus>();
  if (topic.generation() == generation_) return;
  topics::VehicleStatus now{};
  const uint32_t g = topic.read(now);
  if (g == 0) return;   // torn by an interrupt's publish: next time
  status_texts(generation_ == 0 ? nullptr : &last_, now, fn, ctx);
  last_ = now;
  generation_ = g;
}

}  // namespace canopy::flight
