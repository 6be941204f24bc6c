"""``mavquad view``: a live view in the browser of any MAVLink vehicle, of a replayed log, or of ``sim --view``.

Modules, one job each: ``fleet`` (per-system state and its JSON snapshot), ``address`` (connection
strings), ``mavlink_apply`` (a MAVLink message into the fleet), ``mission_sync`` (mission, fence and
rally downloads), ``listener`` (the live source), ``replay`` (tlog and ULog sources), ``sim_feed``
(the simulation as a source), ``web`` (the aiohttp server and WebSocket), ``cli`` (the command).
"""
