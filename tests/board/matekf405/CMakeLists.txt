# Tests of the matekf405 build itself (ctest --preset matekf405): the image fits its budgets.
add_test(NAME matekf405_size_within_budget
         COMMAND ${CMAKE_COMMAND} -DELF=$<TARGET_FILE:canopy_matekf405> -DSIZE=${CMAKE_SIZE}
                 -DFLASH_BUDGET=${CANOPY_F405_FLASH_BUDGET} -DSRAM_BUDGET=${CANOPY_F405_SRAM_BUDGET}
                 -DCCM_BUDGET=${CANOPY_F405_CCM_BUDGET} -DCHECK=ON
                 -P ${CMAKE_SOURCE_DIR}/boards/matekf405/size_report.cmake)
