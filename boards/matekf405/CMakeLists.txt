# MatekF405 (STM32F405RG) firmware image: canopy_matekf405.elf plus .bin/.hex and a size report.
set(_ld ${CMAKE_CURRENT_SOURCE_DIR}/stm32f405.ld)
# The int8 MTRL model the image carries in flash (network.hpp); empty: an image without one.
set(CANOPY_F405_MODEL ${CMAKE_SOURCE_DIR}/nn/models/f405_forest_int8.mtrl
    CACHE FILEPATH "f405-preset int8 model file embedded in the MatekF405 image (empty: none)")
if(CANOPY_F405_MODEL AND NOT EXISTS "${CANOPY_F405_MODEL}")
  message(FATAL_ERROR "CANOPY_F405_MODEL: ${CANOPY_F405_MODEL} does not exist")
endif()
add_executable(canopy_matekf405 startup.cpp main.cpp network.cpp model_blob.cpp flight_log.cpp ccm.cpp mavlink_link.cpp)
if(CANOPY_F405_MODEL)
  set_source_files_properties(model_blob.cpp PROPERTIES
    COMPILE_DEFINITIONS "CANOPY_F405_MODEL_PATH=\"${CANOPY_F405_MODEL}\";CANOPY_F405_HAS_MODEL=1"
    OBJECT_DEPENDS ${CANOPY_F405_MODEL})
else()
  set_source_files_properties(model_blob.cpp PROPERTIES
    COMPILE_DEFINITIONS "CANOPY_F405_MODEL_PATH=\"\";CANOPY_F405_HAS_MODEL=0")
endif()
set_target_properties(canopy_matekf405 PROPERTIES SUFFIX ".elf" LINK_DEPENDS ${_ld})
target_include_directories(canopy_matekf405 PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(canopy_matekf405 PRIVATE ${CANOPY_WARNINGS})
# -u _printf_float: the CLI prints floats (newlib-nano leaves them out by default).
target_link_options(canopy_matekf405 PRIVATE -T${_ld} -nostartfiles -u _printf_float
  -Wl,-Map=${CMAKE_CURRENT_BINARY_DIR}/canopy_matekf405.map)
target_link_libraries(canopy_matekf405 PRIVATE canopy::flight canopy::stm32 canopy::stm32_usart
  canopy::stm32_spi canopy::stm32_timer canopy::stm32_flash canopy::stm32_frame_uart canopy::bxcan canopy::dronecan_node canopy::hil canopy::imu canopy::base
  canopy::nn_engine canopy::nn_format canopy::ulog canopy::spi_nor canopy::gcs canopy::serial_mux)

# Budgets checked by the size test (bytes). Flash: the 992 KB code region after the vector and
# parameter sectors; SRAM: everything in SRAM including the reserved stack; CCM: 64 KB.
set(CANOPY_F405_FLASH_BUDGET 1048576 CACHE STRING "flash budget in bytes (whole device)")
set(CANOPY_F405_SRAM_BUDGET 131072 CACHE STRING "SRAM budget in bytes")
set(CANOPY_F405_CCM_BUDGET 65536 CACHE STRING "CCM budget in bytes")

set(_elf $<TARGET_FILE:canopy_matekf405>)
add_custom_command(TARGET canopy_matekf405 POST_BUILD
  COMMAND ${CMAKE_OBJCOPY} -O binary ${_elf} ${CMAKE_CURRENT_BINARY_DIR}/canopy_matekf405.bin
  COMMAND ${CMAKE_OBJCOPY} -O ihex ${_elf} ${CMAKE_CURRENT_BINARY_DIR}/canopy_matekf405.hex
  COMMAND ${CMAKE_COMMAND} -DELF=${_elf} -DSIZE=${CMAKE_SIZE}
          -DFLASH_BUDGET=${CANOPY_F405_FLASH_BUDGET} -DSRAM_BUDGET=${CANOPY_F405_SRAM_BUDGET}
          -DCCM_BUDGET=${CANOPY_F405_CCM_BUDGET} "-DMODEL=${CANOPY_F405_MODEL}"
          -DREPORT=${CMAKE_CURRENT_BINARY_DIR}/size_report.txt
          -P ${CMAKE_CURRENT_SOURCE_DIR}/size_report.cmake
  BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/canopy_matekf405.bin
             ${CMAKE_CURRENT_BINARY_DIR}/canopy_matekf405.hex
             ${CMAKE_CURRENT_BINARY_DIR}/size_report.txt
  COMMENT "canopy_matekf405: .bin, .hex and size report"
  VERBATIM)
