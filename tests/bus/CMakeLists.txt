# Bus tests: the lockstep DroneCAN exchange over the userspace bus (host) and over real kernel
# SocketCAN vcan0 with CAN FD inside User-Mode Linux (scripts/uml-vcan), each captured in
# candump -L format and decoded with drivers/canlog + firmware/dronecan.
if(TARGET canopy::socketcan AND TARGET canopy::canlog)
  find_package(Threads REQUIRED)
  string(SHA1 _bus_hash ${CMAKE_CURRENT_BINARY_DIR})
  string(SUBSTRING ${_bus_hash} 0 10 _bus_hash)
  add_executable(bus_exchange bus_exchange.cpp)
  target_include_directories(bus_exchange PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(bus_exchange PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(bus_exchange PRIVATE canopy::socketcan canopy::canlog canopy::dronecan Threads::Threads)
  if(CANOPY_SANITIZE)
    # vptr checks need RTTI; the bus classes are built -fno-rtti (see tests/unit/socketcan).
    target_compile_options(bus_exchange PRIVATE -fno-sanitize=vptr)
  endif()

  add_test(NAME bus_exchange_local
           COMMAND bus_exchange --bus local:ctest-bus-${_bus_hash} --steps 2000
                   --capture ${CMAKE_CURRENT_BINARY_DIR}/local_capture.log)
  set_tests_properties(bus_exchange_local PROPERTIES LABELS "bus" TIMEOUT 60)

  # Exit 77 from scripts/uml-vcan means UML cannot run here; it prints exactly what is missing.
  if(CANOPY_SANITIZE)
    # ASan cannot start inside UML: its shadow memory range collides with UML's user address
    # space layout ("Shadow memory range interleaves with an existing memory mapping").
    add_test(NAME bus_uml_vcan
             COMMAND sh -c "echo 'skipped: AddressSanitizer binaries cannot run inside User-Mode Linux (ASan shadow range collides with the UML address space); the non-sanitized build runs this test'; exit 77")
  else()
    add_test(NAME bus_uml_vcan
             COMMAND ${CMAKE_SOURCE_DIR}/scripts/uml-vcan --timeout 240 --
                     $<TARGET_FILE:bus_exchange> --bus vcan0 --steps 2000
                     --capture ${CMAKE_CURRENT_BINARY_DIR}/vcan_capture.log
             WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  endif()
  set_tests_properties(bus_uml_vcan PROPERTIES LABELS "bus;uml" TIMEOUT 300 SKIP_RETURN_CODE 77)
endif()
