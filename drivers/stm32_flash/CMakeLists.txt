# STM32F4 flash-sector parameter storage (hal::Storage with a RAM shadow and explicit flush).
canopy_module(stm32_flash SOURCES stm32_flash.cpp DEPS canopy::stm32)
