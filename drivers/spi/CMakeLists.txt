# SPI device interface + register helpers (chip-neutral).
canopy_module(spi SOURCES spi.cpp)
