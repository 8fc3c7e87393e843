# SPI IMU driver: MPU6000 / ICM-42688-P as hal::Imu.
canopy_module(imu SOURCES imu.cpp DEPS canopy::spi canopy::base canopy::hal)
