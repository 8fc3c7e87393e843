canopy_test(spi_nor_test SOURCES spi_nor_test.cpp DEPS canopy::spi_nor canopy::ulog)
