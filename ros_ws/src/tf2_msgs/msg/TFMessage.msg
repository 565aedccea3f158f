# A set of transforms, each a parent frame (header.frame_id) -> child_frame_id at header.stamp: what /tf and /tf_static carry.
geometry_msgs/TransformStamped[] transforms
