# nn/model: header-only MTRL topology + presets (constexpr).
canopy_module(nn_model)
