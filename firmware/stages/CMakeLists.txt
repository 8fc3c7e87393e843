# The flight core's stages: one folder each, one public header stating its topics in and out.
# firmware/flight wires them to the scheduler.
canopy_add_module_dirs(firmware/stages)
