# Each flight stage alone, through its public header (topics in, topics out).
canopy_test(stages_test SOURCES stages_test.cpp
  DEPS canopy::stage_imu_filter canopy::stage_estimator canopy::stage_rate canopy::stage_mixer
       canopy::stage_mode_manager canopy::stage_attitude canopy::stage_position canopy::stage_network)
