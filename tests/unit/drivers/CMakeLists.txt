# Hardware-abstraction tests: the STM32 drivers against register-level fakes and chip models.
canopy_test(drivers_stm32_core_test SOURCES stm32_core_test.cpp DEPS canopy::stm32)
canopy_test(drivers_usart_test SOURCES usart_test.cpp DEPS canopy::stm32_usart)
canopy_test(drivers_imu_test SOURCES imu_test.cpp DEPS canopy::imu)
canopy_test(drivers_spi_test SOURCES spi_test.cpp DEPS canopy::stm32_spi canopy::imu)
canopy_test(drivers_timer_test SOURCES timer_test.cpp DEPS canopy::stm32_timer)
canopy_test(drivers_bxcan_test SOURCES bxcan_test.cpp DEPS canopy::bxcan)
canopy_test(drivers_flash_test SOURCES flash_test.cpp DEPS canopy::stm32_flash)
