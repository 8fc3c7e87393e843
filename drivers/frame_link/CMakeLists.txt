# Camera co-processor link: frame format, sender (encode) and the board-side receiver.
canopy_module(frame_link SOURCES frame_link.cpp DEPS canopy::base)
