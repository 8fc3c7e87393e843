# Camera co-processor link: format and receiver (pure bytes), and the USART3 driver against a
# register model. Under UBSan the vptr check needs RTTI for classes built -fno-rtti: off.
function(frame_link_test name)
  canopy_test(${name} ${ARGN})
  if(CANOPY_SANITIZE)
    target_compile_options(${name} PRIVATE -fno-sanitize=vptr)
  endif()
endfunction()
frame_link_test(frame_link_test SOURCES frame_link_test.cpp DEPS canopy::frame_link canopy::nn_model)
frame_link_test(drivers_frame_uart_test SOURCES stm32_frame_uart_test.cpp DEPS canopy::stm32_frame_uart)
