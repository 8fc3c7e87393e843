# SITL integration tests: real canopy-sim + canopy-fw processes over the userspace bus (and
# over real vcan inside User-Mode Linux), flown by `canopy run` at max speed.
if(NOT TARGET canopy-fw OR NOT TARGET canopy OR NOT TARGET canopy-sim)
  message(STATUS "tests/integration: canopy-fw, canopy or canopy-sim missing; SITL flights not built")
  return()
endif()
find_package(nlohmann_json REQUIRED)
canopy_test(sitl_flight_test SOURCES flight_test.cpp
  DEPS nlohmann_json::nlohmann_json canopy::dronecan canopy::canlog LABELS integration)
target_compile_definitions(sitl_flight_test PRIVATE
  CANOPY_LAUNCHER="$<TARGET_FILE:canopy>"
  CANOPY_FW_PATH="$<TARGET_FILE:canopy-fw>"
  CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(sitl_flight_test canopy canopy-sim canopy-fw)
if(CANOPY_SANITIZE)
  # Sanitized processes inside UML run far below 0.1x real time: the vcan flight runs in the
  # plain sitl preset only (its test says so when skipped).
  target_compile_definitions(sitl_flight_test PRIVATE CANOPY_SANITIZED=1)
endif()

# Failure reporting and process hygiene (issue 25): exit codes, bounded inputs, /dev/shm,
# killed children, two vehicles on one bus.
canopy_test(sitl_reliability_test SOURCES reliability_test.cpp DEPS nlohmann_json::nlohmann_json LABELS integration)
target_compile_definitions(sitl_reliability_test PRIVATE
  CANOPY_LAUNCHER="$<TARGET_FILE:canopy>"
  CANOPY_FW_PATH="$<TARGET_FILE:canopy-fw>"
  CANOPY_SIM_PATH="$<TARGET_FILE:canopy-sim>"
  CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(sitl_reliability_test canopy canopy-sim canopy-fw)
if(CANOPY_SANITIZE)
  target_compile_definitions(sitl_reliability_test PRIVATE CANOPY_SANITIZED=1)
endif()

# Autonomous flights (forest, camera, int8 model) + the SITL deadline clock and heading-frame
# guidance (fwauto).
canopy_test(sitl_autonomy_test SOURCES autonomy_test.cpp
  DEPS nlohmann_json::nlohmann_json canopy::board_sitl canopy::autonomy canopy::nn_tools LABELS integration)
target_compile_definitions(sitl_autonomy_test PRIVATE
  CANOPY_LAUNCHER="$<TARGET_FILE:canopy>"
  CANOPY_FW_PATH="$<TARGET_FILE:canopy-fw>"
  CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(sitl_autonomy_test canopy canopy-sim canopy-fw)
if(CANOPY_SANITIZE)
  target_compile_definitions(sitl_autonomy_test PRIVATE CANOPY_SANITIZED=1)
endif()

# The airframe envelope default parameters must fly (issue 25): 8 corners, ~15 s.
canopy_test(sitl_airframes_test SOURCES airframes_test.cpp DEPS nlohmann_json::nlohmann_json LABELS airframes)
target_compile_definitions(sitl_airframes_test PRIVATE
  CANOPY_LAUNCHER="$<TARGET_FILE:canopy>"
  CANOPY_FW_PATH="$<TARGET_FILE:canopy-fw>"
  CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(sitl_airframes_test canopy canopy-sim canopy-fw)
if(CANOPY_SANITIZE)
  target_compile_definitions(sitl_airframes_test PRIVATE CANOPY_SANITIZED=1)
endif()

# Crash detection (issue 25): a motor cut at 5 m ends disarmed within 0.5 s of the flip, named;
# aggressive flight never trips it. ~5 s.
canopy_test(sitl_crash_test SOURCES crash_test.cpp DEPS nlohmann_json::nlohmann_json LABELS integration)
target_compile_definitions(sitl_crash_test PRIVATE
  CANOPY_LAUNCHER="$<TARGET_FILE:canopy>"
  CANOPY_FW_PATH="$<TARGET_FILE:canopy-fw>"
  CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(sitl_crash_test canopy canopy-sim canopy-fw)

# The fault campaign (issue 25, docs/reliability.md): faults x hover / forward / autonomous
# flight with defined outcomes; label `faults`, 29 flights of 0.5-2.5 s (one when sanitized).
canopy_test(sitl_faults_test SOURCES faults_test.cpp DEPS nlohmann_json::nlohmann_json LABELS faults)
target_compile_definitions(sitl_faults_test PRIVATE
  CANOPY_LAUNCHER="$<TARGET_FILE:canopy>"
  CANOPY_FW_PATH="$<TARGET_FILE:canopy-fw>"
  CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(sitl_faults_test canopy canopy-sim canopy-fw)
if(CANOPY_SANITIZE)
  target_compile_definitions(sitl_faults_test PRIVATE CANOPY_SANITIZED=1)
endif()
