# nn/format: model file container (docs/nn-format.md): in-place decode + encode, CRC-32.
canopy_module(nn_format SOURCES format.cpp DEPS canopy::nn_model canopy::base)
