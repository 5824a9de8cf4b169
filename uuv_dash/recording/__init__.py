"""Recordings of runs as MCAP files that Foxglove, PlotJuggler and Rerun open (docs/recording.md).

``foxglove``: the Foxglove message types we write (JSON Schema) and the NED -> z-up frames;
``state``: one control period's numbers as a JSON message and back; ``writer``: ``Recorder``;
``reader``: ``read_recording``. No module here imports the simulator, viser or plotly.
"""
