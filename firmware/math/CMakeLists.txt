# math: header-only (Eigen aliases, Q16.16 Fixed scalar, Euler helpers).
canopy_module(math DEPS Eigen3::Eigen)
