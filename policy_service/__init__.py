"""Choice Policy, behaviour cloning and Diffusion Policy: models, data, training and serving.

Everything a network needs to run (its configuration, normalisation statistics, weights) lives in one
checkpoint (safetensors + JSON). Torch is imported only here, never by the rest of the system.
"""
