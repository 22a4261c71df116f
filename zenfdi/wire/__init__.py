"""The wire: the msgpack codec with its typed header (`codec`), every message type with one `decode`
(`messages`), every key of a run and key matching (`keys`).
"""
