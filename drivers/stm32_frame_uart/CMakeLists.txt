# The camera co-processor link on an STM32 USART (hal::Camera), fed by the receive interrupt.
canopy_module(stm32_frame_uart SOURCES stm32_frame_uart.cpp DEPS canopy::frame_link canopy::stm32_usart)
