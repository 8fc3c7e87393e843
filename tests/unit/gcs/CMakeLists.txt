canopy_test(gcs_test SOURCES gcs_test.cpp DEPS canopy::gcs)
