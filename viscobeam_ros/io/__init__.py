"""Files: YAML configs and params files, run tables (CSV), rosbag2 bags, state-space files.

ROS-free (bags are written with ``mcap`` and ``sqlite3``, read with ``rosbags``).  Public API:
:mod:`.config` (``load_config``, ``render_yaml``), :mod:`.tables` (``write_table``,
``read_table``, ``RunTable``), :mod:`.rosbag2` (``writer.BagWriter``, the file format in
``storage``, ``recovery.recover``, ``playback``), :mod:`.runs` (``read_run``),
:mod:`.modelfiles` (``save``, ``load``), :mod:`.topics` (the ROS interface's names).
Formats: docs/recording.md.
"""
