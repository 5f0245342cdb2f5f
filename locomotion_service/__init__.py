"""The lower body: a 100 Hz locomotion policy (or, without one, a stand controller) turning the robot
state and a base velocity command into leg joint targets for PD. DESIGN.md §5, §6."""
