canopy_test(gcs_test SOURCES gcs_test.cpp DEPS canopy::gcs)
canopy_test(gcs_logs_test SOURCES gcs_logs_test.cpp DEPS canopy::gcs)
canopy_test(gcs_guided_test SOURCES gcs_guided_test.cpp DEPS canopy::gcs)
