canopy_test(spi_nor_test SOURCES spi_nor_test.cpp DEPS canopy::spi_nor canopy::ulog)
# The MatekF405 image's flight log (boards/matekf405/flight_log.cpp) on the host, on the chip model.
canopy_test(f405_flight_log_test SOURCES f405_flight_log_test.cpp ${CMAKE_SOURCE_DIR}/boards/matekf405/flight_log.cpp
  DEPS canopy::spi_nor canopy::ulog canopy::flight canopy::board_host)
target_compile_options(f405_flight_log_test PRIVATE -fno-rtti)
