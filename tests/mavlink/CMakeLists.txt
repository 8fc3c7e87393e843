# firmware/mavlink against node-mavlink (npm, installed once by the tests into NPM_DIR):
# mavlink-codec-check exposes the codec on stdin/stdout (node_interop.js drives both directions);
# sitl_params.js is the ground station for canopy-fw --mavlink (heartbeat, parameter protocol),
# sitl_commands.js for its streams and commands (and bad input), sitl_logs.js for log download,
# sitl_mission.js flies docs/mavlink.md's offboard square and a mission against `canopy sitl`,
# f405_qemu.js for the MatekF405 image's serial link in QEMU. gcs_link.js is the ground station
# they share (frames in, waits, sends, the tally; canopy-fw on a bus of its own).
set(_npm ${CMAKE_CURRENT_BINARY_DIR}/npm)
add_executable(mavlink-codec-check codec_check.cpp)
target_include_directories(mavlink-codec-check PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(mavlink-codec-check PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(mavlink-codec-check PRIVATE canopy::mavlink)

add_test(NAME mavlink_node_interop
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/node_interop.sh node_interop.js ${_npm}
                 $<TARGET_FILE:mavlink-codec-check>)
set_tests_properties(mavlink_node_interop PROPERTIES LABELS "interop" TIMEOUT 180 SKIP_RETURN_CODE 77)

if(TARGET canopy-fw)
  add_test(NAME mavlink_sitl_params
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/node_interop.sh sitl_params.js ${_npm} $<TARGET_FILE:canopy-fw>)
  set_tests_properties(mavlink_sitl_params PROPERTIES LABELS "interop" TIMEOUT 180 SKIP_RETURN_CODE 77)
  add_test(NAME mavlink_sitl_commands
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/node_interop.sh sitl_commands.js ${_npm} $<TARGET_FILE:canopy-fw>)
  set_tests_properties(mavlink_sitl_commands PROPERTIES LABELS "interop" TIMEOUT 180 SKIP_RETURN_CODE 77)
  if(TARGET canopy-sim)   # a flight from MANUAL_CONTROL: arm, althold climb, flood, RC-loss landing
    add_test(NAME mavlink_sitl_flight
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/node_interop.sh sitl_flight.js ${_npm} $<TARGET_FILE:canopy-sim>
                     $<TARGET_FILE:canopy-fw>)
    set_tests_properties(mavlink_sitl_flight PROPERTIES LABELS "interop" TIMEOUT 240 SKIP_RETURN_CODE 77 RUN_SERIAL TRUE)
  endif()
  if(TARGET canopy AND TARGET canopy-sim)   # a logged hover, then its ULog downloaded over MAVLink
    add_test(NAME mavlink_sitl_logs
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/node_interop.sh sitl_logs.js ${_npm} $<TARGET_FILE:canopy>
                     $<TARGET_FILE:canopy-fw> ${CMAKE_CURRENT_SOURCE_DIR}/short_hover.mission
                     ${CMAKE_CURRENT_BINARY_DIR}/work/logs ${CMAKE_BINARY_DIR}/tests/ulog/npm)
    set_tests_properties(mavlink_sitl_logs PROPERTIES LABELS "interop" TIMEOUT 240 SKIP_RETURN_CODE 77)
  endif()
  # docs/mavlink.md's offboard square, then a mission: a real-time flight, so unsanitized builds
  # only (sanitized, the simulator falls behind real time: 106 s, and past the phase timeouts in
  # one of two runs); gcs_guided_test covers the same logic under the sanitizers.
  if(TARGET canopy AND TARGET canopy-sim AND NOT CANOPY_SANITIZE)
    add_test(NAME mavlink_sitl_mission
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/node_interop.sh sitl_mission.js ${_npm} $<TARGET_FILE:canopy>
                     ${CMAKE_SOURCE_DIR}/docs/mavlink.md ${CMAKE_CURRENT_BINARY_DIR}/sitl_mission)
    set_tests_properties(mavlink_sitl_mission PROPERTIES LABELS "interop" TIMEOUT 240 SKIP_RETURN_CODE 77 RUN_SERIAL TRUE)
  endif()
  if(TARGET canopy AND TARGET canopy-sim)   # the headless vehicle and its default port
    add_test(NAME mavlink_canopy_sitl COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/canopy_sitl.sh $<TARGET_FILE:canopy>)
    set_tests_properties(mavlink_canopy_sitl PROPERTIES LABELS "integration" TIMEOUT 60)
  endif()
endif()

# The MatekF405 image in QEMU, its console USART on a loopback socket shared by the CLI and
# MAVLink (boards/matekf405/mavlink_link.hpp): heartbeat, parameter list against `get`, a refused
# arm. CANOPY_F405_ELF and CANOPY_QEMU_ARM come from tests/board.
if(DEFINED CANOPY_F405_ELF)
  add_test(NAME mavlink_f405_qemu
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/node_interop.sh f405_qemu.js ${_npm} ${CANOPY_QEMU_ARM} ${CANOPY_F405_ELF})
  set_tests_properties(mavlink_f405_qemu PROPERTIES LABELS "interop;qemu" TIMEOUT 120 SKIP_RETURN_CODE 77)
endif()
