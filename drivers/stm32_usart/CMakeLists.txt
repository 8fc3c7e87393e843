# STM32 USART console (hal::Console) for the CLI.
canopy_module(stm32_usart SOURCES stm32_usart.cpp DEPS canopy::stm32)
