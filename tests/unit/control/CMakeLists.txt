canopy_test(control_test
  SOURCES filters_test.cpp rate_controller_test.cpp attitude_controller_test.cpp mixer_test.cpp
          outer_loop_test.cpp float_fixed_test.cpp
  DEPS canopy::control canopy::estimation)
