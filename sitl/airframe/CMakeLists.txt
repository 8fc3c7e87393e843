# sitl/airframe: Simbody rigid-body quadcopter (host only).
# Debian's libsimbody-dev installs SimbodyConfig.cmake with imported targets SimTKsimbody,
# SimTKmath, SimTKcommon (include dir /usr/include/simbody); nlohmann-json is header-only.
find_package(Simbody REQUIRED CONFIG)
find_package(nlohmann_json REQUIRED)
canopy_host_library(sitl_airframe
  SOURCES airframe.cpp config.cpp
  DEPS ${Simbody_LIBRARIES} Eigen3::Eigen nlohmann_json::nlohmann_json)
canopy_test(sitl_airframe_test SOURCES airframe_test.cpp DEPS canopy::sitl_airframe)
# Simbody 3.7's headers do not compile as C++20 (ambiguous reversed operator== on its index
# types), so the translation units that include them are C++17; airframe.hpp is Simbody-free.
set_target_properties(canopy_sitl_airframe PROPERTIES CXX_STANDARD 17)
# Debian's Simbody is built without NDEBUG and StateImpl's layout depends on it (debug-only
# members): every TU that includes Simbody headers must leave NDEBUG undefined, or it crashes.
target_compile_options(canopy_sitl_airframe PRIVATE -UNDEBUG)
