"""Recordings (rerun): the recorder, what a scene shows, team-mode parts, rerun tools.

`rolecast.recording.recorder` is the only module that imports rerun, and only when asked.
"""
