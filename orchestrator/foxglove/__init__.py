"""A run as roboticists see it: Foxglove channels, recorded (``run.mcap``) and live.

- :mod:`.channels`: the topics, their schemas (Foxglove's well-known ones in protobuf, and zenfdi's
  own of :mod:`.proto`) and the message builders;
- :mod:`.view`: :class:`~.view.RunView`, the sink the recorder and the lockstep runner feed;
- :mod:`.outlets`: the streaming MCAP writer and the live WebSocket server;
- :mod:`.export`: ``zenfdi export DIR`` for a results folder recorded without ``run.mcap``.
"""
