// MatekF405 MAVLink on the console USART. See mavlink_link.hpp.
#include "boards/matekf405/mavlink_link.hpp"

#include <new>

#include "canopy_version.hpp"

namespace canopy::boards::matekf405 {
namespace {

struct MavlinkStorage {
  alignas(gcs::Link) std::byte link[sizeof(gcs::Link)];
  alignas(serial_mux::SerialMux) std::byte mux[sizeof(serial_mux::SerialMux)];
};

// In SRAM (.bss), constructed at boot: the same place on the chip and in the emulator.
MavlinkStorage g_storage;
gcs::Link* g_link = nullptr;

// PARAM_SET and LOG_ERASE are refused while armed, as the CLI's `set` is.
const char* refuse_while_armed(void* core) {
  return static_cast<flight::FlightCore*>(core)->vehicle().outputs().armed() ? "vehicle is armed" : nullptr;
}

}  // namespace

Status<params::Error> add_serial_params(params::ParamStore& store) { return store.add_group(kSerialParams); }

uint32_t console_baud(const params::ParamStore& store) {
  const auto i = store.get_enum("ser_baud");
  const int32_t idx = i && *i >= 0 && *i < static_cast<int32_t>(std::size(kBaudRates)) ? *i : kDefaultBaudIndex;
  return kBaudRates[idx];
}

serial_mux::SerialMux& start_mavlink(flight::FlightCore& core, hal::Console& port, uint32_t baud) {
  CANOPY_ASSERT(g_link == nullptr);
  MavlinkStorage* s = &g_storage;
  gcs::Config cfg{};
  cfg.version = CANOPY_VERSION;
  cfg.can_reboot = false;   // MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: UNSUPPORTED (not offered yet)
  g_link = new (s->link) gcs::Link(core.params(), cfg);
  g_link->set_write_guard(refuse_while_armed, &core);
  g_link->attach(core.topics(), core.vehicle());
  return *new (s->mux) serial_mux::SerialMux(port, *g_link, baud);
}

gcs::Link& mavlink_link() {
  CANOPY_ASSERT(g_link != nullptr);
  return *g_link;
}

}  // namespace canopy::boards::matekf405
