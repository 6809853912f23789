"""rosbag2 bags (ROS 2 Jazzy layout) without ROS: the storage files and ``metadata.yaml``
(:mod:`.storage`), the crash-tolerant writer (:mod:`.writer`), their repair (:mod:`.recovery`,
reading MCAP files with :mod:`.mcap_scan`) and reading them back (:mod:`.playback`).
Format, durability and recovery: docs/recording.md.
"""
