"""Geometry from the bone meshes: loading, anatomical frames, attachment sites,
IOM placement, cartilage layers, joint gaps and signed distance grids.

Modules: meshes (cached loading), frames (tibia frame, landmarks, mass),
sites (projection, fiber spreading), iom, cartilage, gaps, sdf; closest and
winding are the fast exact distance / inside-test kernels they share.
"""
