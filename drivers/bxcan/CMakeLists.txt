# STM32 bxCAN (classic CAN, DroneCAN frames) as hal::CanBus.
canopy_module(bxcan SOURCES bxcan.cpp DEPS canopy::stm32)
