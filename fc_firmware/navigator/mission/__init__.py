"""Missions: the MAVLink mission microservice and the onboard mission executor (AUTO.MISSION).

``items`` (what is stored and sent), ``validation`` (each item checked, with its
MAV_MISSION_RESULT), ``storage`` (one plan per mission type, replaced whole), ``transfer`` (the
upload / download state machine on simulation time), ``executor`` (flies the stored mission
through the navigator), ``plan`` (scenario ``[mission]`` tables and QGroundControl ``.plan``
files to items). Every module is pure: no sockets, no clocks, no files except ``plan``'s loader.
"""
