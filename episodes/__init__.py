"""Episodes in one process: the simulator, the whole-body controller and a driver (the scripted operator
or a trained policy), for fast demonstration collection with execution noise and closed-loop evaluation."""
