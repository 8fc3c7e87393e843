canopy_module(base SOURCES assert_host.cpp)
if(NOT CANOPY_HOST AND NOT CANOPY_BOARD MATCHES "^linux")  # Linux boards use the host hook
  target_compile_definitions(canopy_base PUBLIC CANOPY_BOARD_PROVIDES_ASSERT)
endif()
