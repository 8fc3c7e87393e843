# firmware/ulog, drivers/ulog_file and `canopy log`, checked by our own walker and by a reader
# no one here wrote (npm @foxglove/ulog).
canopy_test(ulog_test SOURCES ulog_test.cpp DEPS canopy::ulog canopy::ulog_file canopy::params)
