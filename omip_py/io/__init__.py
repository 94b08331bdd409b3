"""Recording readers and writers: ROS1/ROS2 bags and TUM RGB-D folders."""
