# The installable Canopy: the Debian package (cmake/Install.cmake) unpacked and flown.
if(NOT TARGET canopy OR NOT TARGET canopy-fw OR NOT TARGET canopy-sim)
  return()
endif()
if(CANOPY_SANITIZE)
  # A package is never built from sanitized binaries, and cpack + two flights of them take a
  # minute on 2 cores: the plain sitl preset runs this test.
  add_test(NAME install_deb_flight
           COMMAND sh -c "echo 'skipped: sanitized binaries are not packaged; the plain sitl preset runs this test'; exit 77")
else()
  add_test(NAME install_deb_flight
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/deb_flight.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}
                   ${CMAKE_CURRENT_BINARY_DIR}/deb ${CMAKE_BINARY_DIR}/tests/mavlink/npm)
endif()
set_tests_properties(install_deb_flight PROPERTIES LABELS "install" TIMEOUT 120 SKIP_RETURN_CODE 77)
