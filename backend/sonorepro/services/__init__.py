"""Workflows of the clinical server. Routers call these; these call the store, the jobs, control and learning.

Heavy or optional parts (learning, recording, control, the simulator) are imported inside the functions that need
them, so the server starts without the hardware or control modules present.
"""
