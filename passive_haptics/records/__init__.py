"""Records: the MCAP log files of the graph (``mcaplog``) and the experiment report (``report``).

The graph runtime writes logs through ``mcaplog``; nothing here imports the
command line, and the runtime imports nothing from here but the log format.
"""
