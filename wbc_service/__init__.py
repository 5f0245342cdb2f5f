"""Whole-body controller: command mux, arm IK, head tracking, hand mapping and safety."""
