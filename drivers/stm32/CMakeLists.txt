# STM32F4 register layer, clock tree, GPIO, SysTick, IWDG, status LED. Pure C++ against the
# Mmio interface, so it builds (and is tested with register fakes) on the host too.
canopy_module(stm32 SOURCES stm32.cpp DEPS canopy::base canopy::hal)
