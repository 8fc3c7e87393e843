canopy_test(estimation_test SOURCES attitude_estimator_test.cpp position_estimator_test.cpp
            DEPS canopy::estimation)
