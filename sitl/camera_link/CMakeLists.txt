# sitl/camera_link: shared-memory camera frame slot (canopy-sim writes, a hal::Camera reads).
canopy_module(sitl_camera_link HOST_ONLY SOURCES camera_link.cpp DEPS canopy::hal)
canopy_test(sitl_camera_link_test SOURCES camera_link_test.cpp DEPS canopy::sitl_camera_link)

# End to end: the same evaluation flight alone and as several copies beside a CPU hog gives
# byte-identical track.csv / network.csv (camera frames in the lockstep). Needs canopy-evaluate,
# canopy-sim and canopy-fw built (bin/); exit 77 (skipped) when they are not. Sanitized builds fly
# 3 s of mode auto and one loaded copy (the renderer and the network are ~10x slower: ~60 s).
if(EXISTS ${CMAKE_SOURCE_DIR}/sitl/evaluate/CMakeLists.txt AND EXISTS ${CMAKE_SOURCE_DIR}/boards/sitl/CMakeLists.txt)
  if(CANOPY_SANITIZE)
    set(_lockstep_args --seconds 3 --copies 1 --timeout 500)
    set(_lockstep_timeout 600)
  else()
    set(_lockstep_args --seconds 10 --copies 3 --timeout 200)
    set(_lockstep_timeout 240)
  endif()
  add_test(NAME sitl_camera_link.flight_reproducible_under_load
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/flight_reproducible_test.py
                   $<TARGET_FILE:canopy-evaluate> ${_lockstep_args})
  set_tests_properties(sitl_camera_link.flight_reproducible_under_load PROPERTIES
                       SKIP_RETURN_CODE 77 TIMEOUT ${_lockstep_timeout} LABELS "integration;sitl")
endif()
