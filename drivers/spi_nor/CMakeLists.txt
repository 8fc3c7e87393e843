# JEDEC SPI NOR flash (W25Q128FV, M25P16) over spi::Device, and a ulog::Sink on it.
canopy_module(spi_nor SOURCES spi_nor.cpp DEPS canopy::spi canopy::ulog canopy::base)
