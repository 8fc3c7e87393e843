# STM32 timer motor outputs (PWM / OneShot125 / DShot via DMA burst) using firmware/esc.
canopy_module(stm32_timer SOURCES stm32_timer.cpp DEPS canopy::stm32 canopy::esc)
