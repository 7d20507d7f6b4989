"""Reading logs: MCAP frame sources (ROS 2 CDR and Foxglove protobuf), PointCloud2, TF."""
