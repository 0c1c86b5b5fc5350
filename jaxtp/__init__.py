"""jaxtp: Huebotter et al. 2022 in JAX/Flax."""
