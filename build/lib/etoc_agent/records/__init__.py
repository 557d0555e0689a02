"""The run records: where a bag is written, read, recovered and turned into tables.

One place each, with dependencies one way (each module imports only those above it):

- ``model``: the records themselves, typed: ``etoc.run``, ``etoc.result``, the link
  table, ``metadata.yaml`` (rosbag2's), ``custom_data``;
- ``writer``: the supervisor's bag writer (crash-safe: synced, ``metadata.yaml`` live);
- ``reader``: decodes a bag, finished or cut short, into a ``Recording``;
- ``recover``: ``etoc recover``, a torn or unindexed bag made valid again;
- ``twin_folder``: the ``etoc simulate --out`` folder, written and read;
- ``frames``: either kind of run as pandas tables;
- ``summary``: what ``etoc inspect`` prints of a bag.

``etoc_agent.cli.report`` (figures, report.md) and ``etoc_agent.cli.main`` build on these.
Nothing here imports rclpy; importing the package imports nothing heavy.
"""
