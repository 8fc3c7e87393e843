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
# The receiver on an emulated F405 (QEMU netduinoplus2 USART3, ~2-8 s): frames packed by an
# independent Python encoder, a corrupt one between two good ones is refused. Skips (77)
# without arm-none-eabi-g++ or qemu-system-arm.
# Not in the sanitizer build (nothing host-side to sanitize).
if(NOT CANOPY_SANITIZE)
  add_test(NAME board_frame_link_qemu_usart3
           COMMAND /usr/bin/python3 ${CMAKE_SOURCE_DIR}/bench/frame_link/qemu_link_rate.py
                   ${CMAKE_CURRENT_BINARY_DIR}/qemu_usart3 --check)
  set_tests_properties(board_frame_link_qemu_usart3 PROPERTIES LABELS qemu SKIP_RETURN_CODE 77 TIMEOUT 120)
  # The same receiver fed by ARM semihosting (SYS_READ of a host file) under -icount shift=3,
  # the emulation-only frame channel for HIL (~3 s, mostly the cross-compile).
  add_test(NAME board_frame_link_qemu_semihost
           COMMAND /usr/bin/python3 ${CMAKE_SOURCE_DIR}/bench/frame_link/qemu_semihost_rate.py
                   ${CMAKE_CURRENT_BINARY_DIR}/qemu_semihost --check)
  set_tests_properties(board_frame_link_qemu_semihost PROPERTIES LABELS qemu SKIP_RETURN_CODE 77 TIMEOUT 120)
endif()
