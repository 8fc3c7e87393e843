# sitl/log: `canopy log` (canopy_log.py, installed as bin/canopy-log) and canopy-ulog-synth
# (a synthetic flight logged with firmware/ulog, for tests and benchmarks).
add_executable(canopy-ulog-synth ulog_synth.cpp)
target_include_directories(canopy-ulog-synth PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(canopy-ulog-synth PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy-ulog-synth PRIVATE canopy::ulog_file canopy::ulog canopy::params)
set_target_properties(canopy-ulog-synth PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# The Python tool goes next to the canopy launcher, which finds and runs it for `canopy log`.
add_custom_command(OUTPUT ${CMAKE_BINARY_DIR}/bin/canopy-log
  COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_BINARY_DIR}/bin
  COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/canopy_log.py ${CMAKE_BINARY_DIR}/bin/canopy-log
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/canopy_log.py
  COMMENT "canopy-log (sitl/log/canopy_log.py)")
add_custom_target(canopy-log ALL DEPENDS ${CMAKE_BINARY_DIR}/bin/canopy-log)
