// mavlink_link (MatekF405): MAVLink v2 on the console USART, shared with the CLI the way
// Betaflight shares MSP and the CLI (firmware/serial_mux: a 0xFD/0xFE start byte hands the port
// to the link, 3 s without a frame gives it back). Owns the board's gcs::Link (heartbeat,
// streams, parameter protocol over the core's store, commands with the vehicle's refusals) and
// the `ser_baud` parameter (the console's baud rate, CLI and MAVLink alike, applied at boot).
// The link and the mux (~7 KB) are static storage in SRAM, constructed here at boot (placement
// new; no heap).
#pragma once

#include <cstdint>

#include "firmware/flight/flight.hpp"
#include "firmware/serial_mux/serial_mux.hpp"

namespace canopy::boards::matekf405 {

inline constexpr const char* kBaudNames[] = {"57600", "115200", "921600"};
inline constexpr uint32_t kBaudRates[] = {57'600, 115'200, 921'600};
inline constexpr int32_t kDefaultBaudIndex = 1;   // 115200: the console's rate at boot
inline constexpr params::ParamDef kSerialParams[] = {
    params::enum_param("ser_baud", kDefaultBaudIndex, kBaudNames,
                       "console USART baud (CLI and MAVLink), applied at boot"),
};

// Registers ser_baud; before FlightCore::init() (which loads the stored values).
Status<params::Error> add_serial_params(params::ParamStore& store);
// ser_baud's rate (the default when unset or unreadable).
uint32_t console_baud(const params::ParamStore& store);

// Builds the link over `core` and the mux over `port` at `baud`. Once, after
// FlightCore::init(). The mux is what the CLI reads and writes.
serial_mux::SerialMux& start_mavlink(flight::FlightCore& core, hal::Console& port, uint32_t baud);
gcs::Link& mavlink_link();   // after start_mavlink()

}  // namespace canopy::boards::matekf405
