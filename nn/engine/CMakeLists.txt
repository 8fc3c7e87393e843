# nn/engine: float reference, int8 reference and optimised int8 engine (header-only for now).
canopy_module(nn_engine DEPS canopy::nn_format canopy::nn_model canopy::base)
