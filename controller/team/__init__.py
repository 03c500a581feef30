"""The team's references, pure: the leader's path, formation slots, obstacle avoidance and the
planner that picks among them. Imports the laws' types, no I/O.

Modules
-------
path        leader reference paths (lines, arcs, speed profile)
formation   formation shapes and follower references
avoidance   stationary-rectangle bypass and moving-UAV evasion laws
planner     the team's planner: path, formation, avoidance modes
"""
