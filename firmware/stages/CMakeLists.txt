# The flight core's stages: one folder each, one public header stating its topics in and out.
# firmware/flight wires them to the scheduler.
canopy_add_module_dirs(firmware/stages)

# Link-time optimisation across the stage libraries and the wiring (firmware/flight): a task's
# stage calls inline into it as they did when the core was one library (bench/flight,
# docs/performance.md).
include(CheckIPOSupported)
check_ipo_supported(RESULT CANOPY_FLIGHT_IPO LANGUAGES CXX)
if(CANOPY_FLIGHT_IPO)
  foreach(_t flight stage_attitude stage_estimator stage_imu_filter stage_mixer stage_mode_manager
             stage_network stage_position stage_rate)
    if(TARGET canopy_${_t})
      get_target_property(_type canopy_${_t} TYPE)
      if(NOT _type STREQUAL "INTERFACE_LIBRARY")
        set_property(TARGET canopy_${_t} PROPERTY INTERPROCEDURAL_OPTIMIZATION ON)
      endif()
    endif()
  endforeach()
else()
  # (On the bare-metal boards CMake's test program cannot link: no C library syscalls.)
  message(STATUS "flight core without link-time optimisation (the toolchain's IPO check failed)")
endif()
