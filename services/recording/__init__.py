"""Recording, replay and episode datasets.

Raw recordings are MCAP files with one channel per key and the original msgpack bytes
(``mcap_log``, ``recorder``, ``replay``, ``foxglove``); episode datasets for learning are directories
of memory-mappable arrays (``episodes``, ``assembler``, ``build``, ``sampler``, ``summary``, ``view``,
``lerobot``). Every class here is transport-free except the service shells in ``service``.
"""
