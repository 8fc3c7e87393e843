canopy_module(flight SOURCES flight.cpp flight_cli.cpp flight_status_text.cpp
  DEPS canopy::stage_position canopy::stage_crash_detect canopy::stage_sensor_check canopy::stage_network canopy::stage_mode_manager canopy::stage_attitude canopy::stage_rate canopy::stage_mixer canopy::stage_imu_filter canopy::stage_estimator canopy::stage_convert canopy::topics canopy::autonomy canopy::nn_engine canopy::vehicle canopy::battery canopy::control canopy::estimation canopy::console canopy::params
       canopy::scheduler canopy::math canopy::hal canopy::base Eigen3::Eigen)
