"""Episodes, and the verbs that play them (``chorus collect``, ``chorus eval``, ``chorus demo``; ``chorus
policy eval`` plays through them too), each with a driver: the scripted operator or a trained policy.

On the bus (``stack``, ``conductor``): the whole stack as processes over Zenoh, in lockstep or real time,
one episode after another. In one process (``inprocess``, ``batch``, ``grid``): simulator, whole-body
controller and driver without a bus, for fast demonstration collection with execution noise and
closed-loop evaluation grids."""
