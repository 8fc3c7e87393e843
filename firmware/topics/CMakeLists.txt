canopy_module(topics DEPS canopy::base)
