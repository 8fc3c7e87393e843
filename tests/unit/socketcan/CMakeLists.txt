if(TARGET canopy::socketcan)
  canopy_test(socketcan_test SOURCES socketcan_test.cpp DEPS canopy::socketcan)
  if(CANOPY_SANITIZE)
    # UBSan's vptr check needs RTTI for the dynamic type; the bus classes live in a -fno-rtti
    # module (firmware discipline), so calls through Bus* / shared_ptr cannot be checked.
    target_compile_options(socketcan_test PRIVATE -fno-sanitize=vptr)
  endif()
endif()
if(TARGET canopy::canlog)
  canopy_test(canlog_test SOURCES canlog_test.cpp DEPS canopy::canlog)
endif()
