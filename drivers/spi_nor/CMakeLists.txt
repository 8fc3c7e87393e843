# JEDEC SPI NOR flash (W25Q128FV, M25P16) over spi::Device, and LogStore: flight logs on it (a ulog::Sink).
canopy_module(spi_nor SOURCES spi_nor.cpp DEPS canopy::spi canopy::ulog canopy::base)
