# hover_thrust: the hover-thrust Kalman filter (not wired into firmware/flight yet).
canopy_module(hover_thrust SOURCES hover_thrust.cpp)
