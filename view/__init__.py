"""``chorus view``: a live stack, an MCAP recording or an episode dataset shown in Rerun.

The core (``logger``) turns Chorus messages and episode arrays into Rerun data on a recording stream and
knows nothing of where they come from; each source (``dataset_source``, ``recording_source``,
``live_source``) feeds it from one kind of input.
"""
