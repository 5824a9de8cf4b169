"""Recordings of runs as MCAP files that Foxglove, PlotJuggler and Rerun open (docs/recording.md).

``foxglove``: the Foxglove message types we write (JSON Schema) and the NED -> z-up frames;
``scene``: the 3D scene and the Foxglove layout; ``state``: the ``/uuv/state`` message's fields
and back to arrays; ``periods``: a control period's three messages as templates and values;
``assemble``: message records from templates, many at a time (a compiled kernel);
``mcapfile``: the MCAP file, chunk by chunk; ``writer``: ``Recorder``; ``reader``:
``read_recording``. No module here imports the simulator, viser or plotly.
"""
