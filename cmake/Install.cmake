# Install layout and the Debian package (host builds only):
#   bin/                     the tools (canopy, canopy-fw, canopy-sim, ..., mtrl-*)
#   share/canopy/nn/models   the shipped networks (found by the tools as <exe>/../share/canopy)
#   share/canopy/missions    the example missions (hover.mission, ...)
#   share/canopy/sitl/evaluate/plot_evaluation.py   canopy evaluate's plotting helper
#   share/doc/canopy         README.md and docs/
#   cmake --install build/sitl --prefix DIR     or     cpack -G DEB --config build/sitl/CPackConfig.cmake
include(GNUInstallDirs)

set(CANOPY_INSTALLED_TOOLS
    canopy canopy-fw canopy-sim canopy-evaluate canopy-collect canopy-render
    mtrl-describe mtrl-infer mtrl-embed mtrl-random-model mtrl-constant-model mtrl-quantize mtrl-compare)
set(CANOPY_SHARE_DIR ${CMAKE_INSTALL_DATADIR}/canopy)

# Targets are defined in their folders, after this file is included: install them at the end.
function(canopy_install_rules)
  foreach(_t IN LISTS CANOPY_INSTALLED_TOOLS)
    if(NOT TARGET ${_t})
      message(FATAL_ERROR "install: tool target ${_t} is not defined (update CANOPY_INSTALLED_TOOLS)")
    endif()
  endforeach()
  install(TARGETS ${CANOPY_INSTALLED_TOOLS} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  install(DIRECTORY ${CMAKE_SOURCE_DIR}/nn/models/ DESTINATION ${CANOPY_SHARE_DIR}/nn/models
          FILES_MATCHING PATTERN "*.mtrl" PATTERN "README.md")
  install(DIRECTORY ${CMAKE_SOURCE_DIR}/tests/integration/missions/ DESTINATION ${CANOPY_SHARE_DIR}/missions
          FILES_MATCHING PATTERN "*.mission")
  install(FILES ${CMAKE_SOURCE_DIR}/sitl/evaluate/plot_evaluation.py DESTINATION ${CANOPY_SHARE_DIR}/sitl/evaluate)
  install(FILES ${CMAKE_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
  install(DIRECTORY ${CMAKE_SOURCE_DIR}/docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/docs)
endfunction()

set(CPACK_PACKAGE_NAME canopy)
set(CPACK_PACKAGE_VENDOR "Canopy")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
    "Open quadcopter flight stack: firmware core, Simbody SITL over DroneCAN, int8 MTRL pilot")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT "Canopy developers <canopy@localhost>")
set(CPACK_STRIP_FILES ON)                      # the build keeps debug info; the package does not
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)        # canopy_<version>_<arch>.deb
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)         # Depends from dpkg-shlibdeps on what the tools link
# canopy evaluate's plots; canopy-fw/canopy-sim use no python.
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "python3, python3-matplotlib")
set(CPACK_GENERATOR DEB)
include(CPack)
