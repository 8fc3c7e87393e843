# firmware/ulog, drivers/ulog_file and `canopy log`, checked by our own walker and by a reader
# no one here wrote (npm @foxglove/ulog).
canopy_test(ulog_test SOURCES ulog_test.cpp DEPS canopy::ulog canopy::ulog_file canopy::params)

# File-level checks (tests/ulog/file_tests.sh). ulog_npm_install fetches @foxglove/ulog 2.3.x
# with npm into this build folder once; without npm or the registry the foxglove cases skip.
set(_ulog_npm ${CMAKE_CURRENT_BINARY_DIR}/npm)
set(_ulog_script ${CMAKE_CURRENT_SOURCE_DIR}/file_tests.sh)
add_test(NAME ulog_npm_install COMMAND ${_ulog_script} npm_install ${CMAKE_BINARY_DIR}/bin ${_ulog_npm}
         ${CMAKE_CURRENT_BINARY_DIR}/work/npm_install)
set_tests_properties(ulog_npm_install PROPERTIES FIXTURES_SETUP ulog_npm LABELS ulog TIMEOUT 240)
foreach(_case foxglove_full foxglove_truncated kill9 file_size_limit failing_sink cli)
  add_test(NAME ulog_${_case} COMMAND ${_ulog_script} ${_case} ${CMAKE_BINARY_DIR}/bin ${_ulog_npm}
           ${CMAKE_CURRENT_BINARY_DIR}/work/${_case})
  set_tests_properties(ulog_${_case} PROPERTIES LABELS ulog SKIP_RETURN_CODE 77 TIMEOUT 60)
endforeach()
set_tests_properties(ulog_foxglove_full ulog_foxglove_truncated ulog_kill9 PROPERTIES FIXTURES_REQUIRED ulog_npm)

# The same writer built for the STM32F405 and run in QEMU; its streamed log read by @foxglove/ulog.
add_test(NAME ulog_m4_qemu_foxglove COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/m4_qemu_log.sh ${CMAKE_BINARY_DIR}/bin
         ${_ulog_npm} ${CMAKE_CURRENT_BINARY_DIR}/work/m4_qemu)
set_tests_properties(ulog_m4_qemu_foxglove PROPERTIES LABELS ulog SKIP_RETURN_CODE 77 TIMEOUT 120
                     FIXTURES_REQUIRED ulog_npm)

# canopy-fw --ulog on a real SITL flight (canopy run, hover mission; tests/ulog/sitl_flight.sh).
if(TARGET canopy-fw AND TARGET canopy AND TARGET canopy-sim)
  foreach(_case hover kill9 failsafe full bad_path)
    add_test(NAME ulog_sitl_${_case} COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/sitl_flight.sh ${_case} ${CMAKE_BINARY_DIR}/bin
             ${_ulog_npm} ${CMAKE_CURRENT_BINARY_DIR}/work/sitl_${_case} ${CMAKE_SOURCE_DIR})
    set_tests_properties(ulog_sitl_${_case} PROPERTIES LABELS ulog SKIP_RETURN_CODE 77 TIMEOUT 300)
  endforeach()
  set_tests_properties(ulog_sitl_hover ulog_sitl_kill9 PROPERTIES FIXTURES_REQUIRED ulog_npm)
  # `canopy fly`'s default logs/*.ulg, the TUI driven by keys in a private tmux server.
  add_test(NAME ulog_fly_tui COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/fly_tui.sh ${CMAKE_BINARY_DIR}/bin
           ${CMAKE_CURRENT_BINARY_DIR}/work/fly_tui)
  set_tests_properties(ulog_fly_tui PROPERTIES LABELS ulog SKIP_RETURN_CODE 77 TIMEOUT 60)
endif()

# The MatekF405 image's own flight log (RAM store), streamed over USART1 in QEMU.
if(TARGET canopy-fw AND DEFINED CANOPY_F405_ELF)
  add_test(NAME ulog_f405_qemu_stream
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/f405_log_stream.py --qemu ${CANOPY_QEMU_ARM}
                   --elf ${CANOPY_F405_ELF} --fw $<TARGET_FILE:canopy-fw> --npm ${_ulog_npm}
                   --work ${CMAKE_CURRENT_BINARY_DIR}/work/f405_stream)
  set_tests_properties(ulog_f405_qemu_stream PROPERTIES LABELS "ulog;qemu" SKIP_RETURN_CODE 77 TIMEOUT 120
                       FIXTURES_REQUIRED ulog_npm)
endif()
