"""Training-data sources for the offline model tools: rosbag2 bags of builds and CSV files.

ROS-free (reads bags with ``rosbags``, no ``rclpy``). Units are SI (m, m/s).
"""

from .sources import find_bags, load_sequences, read_bag_sequences

__all__ = ['find_bags', 'load_sequences', 'read_bag_sequences']
