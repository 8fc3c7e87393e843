# hover_thrust: the hover-thrust Kalman filter (run by firmware/stages/position).
canopy_module(hover_thrust SOURCES hover_thrust.cpp)
