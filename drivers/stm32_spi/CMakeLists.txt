# STM32 SPI master (spi::Device), polled with bounded waits.
canopy_module(stm32_spi SOURCES stm32_spi.cpp DEPS canopy::stm32 canopy::spi)
