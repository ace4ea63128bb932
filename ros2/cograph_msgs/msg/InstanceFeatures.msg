# One FO image's per-instance features (cograph's frame format, README
# "With ROS 2 and Foxglove"): `data` holds rows of `dim` floats, row i being
# the feature of the FO image's instance i (its blue channel); row 0 is
# unused. The header's stamp is the FO image's.
std_msgs/Header header
uint32 dim
float32[] data
