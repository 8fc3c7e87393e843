# Board tests run from the host build: the MatekF405 image (built by the matekf405 preset;
# scripts/test builds board presets first) is size-checked and booted in QEMU's
# netduinoplus2 (STM32F405), and its CLI is driven over USART1. Each test skips (exit 77)
# with a message when the image or qemu-system-arm is missing.
set(CANOPY_F405_ELF ${CMAKE_SOURCE_DIR}/build/matekf405/boards/matekf405/canopy_matekf405.elf
    CACHE FILEPATH "MatekF405 image the QEMU tests boot")
find_program(CANOPY_QEMU_ARM qemu-system-arm)
if(NOT CANOPY_QEMU_ARM)
  set(CANOPY_QEMU_ARM qemu-system-arm)
endif()
set(_py /usr/bin/python3)
set(_harness ${CMAKE_CURRENT_SOURCE_DIR}/qemu_f405.py)

foreach(_check banner clock_fallback imu_absent version status tasks board network network_corrupt
               network_wrong_preset camera_frames tasks_icount)
  add_test(NAME board_matekf405_qemu_${_check}
           COMMAND ${_py} ${_harness} --qemu ${CANOPY_QEMU_ARM} --elf ${CANOPY_F405_ELF} ${_check})
  set_tests_properties(board_matekf405_qemu_${_check} PROPERTIES
    LABELS "board;qemu" SKIP_RETURN_CODE 77 TIMEOUT 120)
endforeach()

add_test(NAME board_matekf405_size_within_budget
         COMMAND ${_py} ${CMAKE_CURRENT_SOURCE_DIR}/size_check.py --elf ${CANOPY_F405_ELF}
                 --script ${CMAKE_SOURCE_DIR}/boards/matekf405/size_report.cmake)
set_tests_properties(board_matekf405_size_within_budget PROPERTIES
  LABELS "board" SKIP_RETURN_CODE 77 TIMEOUT 60)

# The linux-aarch64 preset's unit tests (cross-built by scripts/test before the host presets)
# run under qemu-aarch64-static through that build's own ctest. Plain host build only: the
# sanitizer preset would just run the same aarch64 binaries again.
set(CANOPY_AARCH64_BUILD ${CMAKE_SOURCE_DIR}/build/linux-aarch64
    CACHE PATH "linux-aarch64 build whose unit tests run under qemu-aarch64-static")
if(NOT CANOPY_SANITIZE)
  add_test(NAME board_linux_aarch64_unit_tests_under_qemu
           COMMAND ${_py} ${CMAKE_CURRENT_SOURCE_DIR}/aarch64_ctest.py --build ${CANOPY_AARCH64_BUILD})
  set_tests_properties(board_linux_aarch64_unit_tests_under_qemu PROPERTIES
    LABELS "board;aarch64" SKIP_RETURN_CODE 77 TIMEOUT 600)
endif()

# canopy run --board linux-aarch64: the aarch64 image (that build's canopy-linux) flies the short
# board hover mission against canopy-sim under qemu-aarch64-static (~20 s, real time), and the
# launcher's refusals when qemu or the image is missing (~1 s); `process`: canopy-linux's
# --version and a local-bus run that ends with its bus file removed (~2 s).
set(CANOPY_AARCH64_IMAGE ${CANOPY_AARCH64_BUILD}/boards/linux-aarch64/canopy-linux)
if(TARGET canopy AND TARGET canopy-sim AND NOT CANOPY_SANITIZE)
  foreach(_check hover missing process)
    add_test(NAME board_linux_aarch64_flight_${_check}
             COMMAND ${_py} ${CMAKE_CURRENT_SOURCE_DIR}/aarch64_flight.py --canopy $<TARGET_FILE:canopy>
                     --image ${CANOPY_AARCH64_IMAGE}
                     --mission ${CMAKE_SOURCE_DIR}/tests/integration/missions/board_hover.mission ${_check})
    set_tests_properties(board_linux_aarch64_flight_${_check} PROPERTIES
      LABELS "board;aarch64" SKIP_RETURN_CODE 77 TIMEOUT 120 RUN_SERIAL TRUE)
  endforeach()
endif()
# canopy run --board matekf405: the F405 image in qemu-system-arm (-icount shift=3) in lockstep
# with canopy-sim through canopy-hil flies tests/integration/missions/f405_hover.mission
# (~9 s simulated, 53-140 s wall at HIL's 0.08-0.2x), and the refusals when qemu or the image is missing (~1 s).
if(TARGET canopy AND TARGET canopy-sim AND TARGET canopy-hil AND NOT CANOPY_SANITIZE)
  foreach(_check hover missing)
    add_test(NAME board_matekf405_flight_${_check}
             COMMAND ${_py} ${CMAKE_CURRENT_SOURCE_DIR}/f405_flight.py --canopy $<TARGET_FILE:canopy>
                     --image ${CANOPY_F405_ELF}
                     --mission ${CMAKE_SOURCE_DIR}/tests/integration/missions/f405_hover.mission ${_check})
    set_tests_properties(board_matekf405_flight_${_check} PROPERTIES
      LABELS "board;qemu" SKIP_RETURN_CODE 77 TIMEOUT 300 RUN_SERIAL TRUE)
  endforeach()
endif()
# The board's own CLI during a HIL flight (f405_hover.mission, the CLI on canopy-hil's socket as
# canopy fly's pane has it): `tasks` mid-flight shows the rate loop's late count and the network
# slot, two floats set before lockstep stick (`get`), no CLI job of the built-ins over 150 us of
# board time, the board's deepest stack within its reserve (~30-50 s wall).
if(TARGET canopy AND TARGET canopy-sim AND TARGET canopy-hil AND NOT CANOPY_SANITIZE)
  add_test(NAME board_matekf405_hil_cli
           COMMAND ${_py} ${CMAKE_CURRENT_SOURCE_DIR}/f405_cli.py --canopy $<TARGET_FILE:canopy>
                   --image ${CANOPY_F405_ELF}
                   --mission ${CMAKE_SOURCE_DIR}/tests/integration/missions/f405_hover.mission)
  set_tests_properties(board_matekf405_hil_cli PROPERTIES
    LABELS "board;qemu" SKIP_RETURN_CODE 77 TIMEOUT 300 RUN_SERIAL TRUE)
endif()
# The network on the emulated F405 (frames from canopy-sim by semihosting) vs the host's int8
# engine (mtrl-infer) on every frame of a short autonomous forest flight (auto_short.mission,
# ~12 s simulated; ~3-4 min wall at HIL's ~0.06-0.1x with the network).
if(TARGET canopy AND TARGET canopy-sim AND TARGET canopy-hil AND TARGET mtrl-infer AND NOT CANOPY_SANITIZE)
  add_test(NAME board_matekf405_network_matches_host
           COMMAND ${_py} ${CMAKE_CURRENT_SOURCE_DIR}/f405_network_match.py --canopy $<TARGET_FILE:canopy>
                   --image ${CANOPY_F405_ELF} --infer $<TARGET_FILE:mtrl-infer>
                   --model ${CMAKE_SOURCE_DIR}/nn/models/f405_forest_int8.mtrl
                   --mission ${CMAKE_SOURCE_DIR}/tests/integration/missions/auto_short.mission)
  set_tests_properties(board_matekf405_network_matches_host PROPERTIES
    LABELS "board;qemu;nn" SKIP_RETURN_CODE 77 TIMEOUT 900 RUN_SERIAL TRUE)
endif()
# The network on the aarch64 image vs x86 (mtrl-infer) on every frame of a short autonomous
# forest flight: outputs bit-identical (~20 s, real time).
if(TARGET canopy AND TARGET canopy-sim AND TARGET mtrl-infer AND NOT CANOPY_SANITIZE)
  add_test(NAME board_linux_aarch64_network_matches_x86
           COMMAND ${_py} ${CMAKE_CURRENT_SOURCE_DIR}/aarch64_network_match.py --canopy $<TARGET_FILE:canopy>
                   --image ${CANOPY_AARCH64_IMAGE} --infer $<TARGET_FILE:mtrl-infer>
                   --model ${CMAKE_SOURCE_DIR}/nn/models/f405_forest_int8.mtrl
                   --mission ${CMAKE_SOURCE_DIR}/tests/integration/missions/auto_short.mission)
  set_tests_properties(board_linux_aarch64_network_matches_x86 PROPERTIES
    LABELS "board;aarch64;nn" SKIP_RETURN_CODE 77 TIMEOUT 120 RUN_SERIAL TRUE)
endif()

# Hardware in the loop: the QEMU image in HIL mode against the host build of the same core.
# Plain host build only: under ASan the host side triples the run time (~25 s) for no gain.
if(TARGET canopy::flight AND TARGET canopy::hil AND NOT CANOPY_SANITIZE)
  canopy_test(board_hil_test SOURCES hil_test.cpp DEPS canopy::flight canopy::hil
              LABELS "board;qemu")
  target_compile_definitions(board_hil_test PRIVATE
    CANOPY_F405_ELF_PATH="${CANOPY_F405_ELF}" CANOPY_QEMU_ARM_PATH="${CANOPY_QEMU_ARM}")
endif()

# One f405-preset int8 inference on the emulated Cortex-M4 (QEMU netduinoplus2) against the
# host reference, every layer and the outputs bit for bit (tests/board/nn_m4/, runs
# bench/nn/m4_qemu.sh; ~6 s, mostly the cross-compile). Plain host build only: under ASan it
# would only re-check the same host tools.
if(TARGET mtrl-infer AND TARGET mtrl-embed AND TARGET mtrl-random-model AND TARGET mtrl-describe
   AND NOT CANOPY_SANITIZE)
  add_test(NAME board_nn_f405_qemu_matches_host
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/nn_m4/nn_m4_qemu_test.sh ${CMAKE_BINARY_DIR})
  set_tests_properties(board_nn_f405_qemu_matches_host PROPERTIES
    LABELS "board;qemu;nn" SKIP_RETURN_CODE 77 TIMEOUT 150)
endif()
