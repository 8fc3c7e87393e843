if(TARGET canopy::socketcan)
  canopy_test(socketcan_test SOURCES socketcan_test.cpp DEPS canopy::socketcan)
  if(CANOPY_SANITIZE)
    # UBSan's vptr check needs RTTI for the dynamic type; the bus classes live in a -fno-rtti
    # module (firmware discipline), so calls through Bus* / shared_ptr cannot be checked.
    target_compile_options(socketcan_test PRIVATE -fno-sanitize=vptr)
  else()
    # The SocketcanKernel.* tests skip on a host without AF_CAN; here they run against real
    # vcan0 inside User-Mode Linux (exit 77 = UML cannot run; ASan cannot run inside UML).
    add_test(NAME socketcan_kernel_uml
             COMMAND ${CMAKE_SOURCE_DIR}/scripts/uml-vcan --timeout 120 --
                     $<TARGET_FILE:socketcan_test> --gtest_filter=SocketcanKernel.*
             WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
    set_tests_properties(socketcan_kernel_uml PROPERTIES LABELS "bus;uml" TIMEOUT 180 SKIP_RETURN_CODE 77)
  endif()
endif()
if(TARGET canopy::canlog)
  canopy_test(canlog_test SOURCES canlog_test.cpp DEPS canopy::canlog canopy::dronecan)
endif()
