# The installable Canopy: the Debian package (cmake/Install.cmake) unpacked and flown.
if(NOT TARGET canopy OR NOT TARGET canopy-fw OR NOT TARGET canopy-sim)
  return()
endif()
add_test(NAME install_deb_flight
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/deb_flight.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}
                 ${CMAKE_CURRENT_BINARY_DIR}/deb ${CMAKE_BINARY_DIR}/tests/mavlink/npm)
set_tests_properties(install_deb_flight PROPERTIES LABELS "install" TIMEOUT 120 SKIP_RETURN_CODE 77)
