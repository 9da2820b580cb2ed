"""PFACO: potential-field ant colony path planning for ROS 2."""
