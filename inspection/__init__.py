"""The shared pure model: target, POIs, camera visibility, information cost, relative orbits.

Imports only numpy, scipy, trimesh (with embreex) and the standard library: no transport, no logging.
"""
