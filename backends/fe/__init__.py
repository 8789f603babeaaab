"""What the finite-element deck writers share (LS-DYNA keyword deck, CalculiX .inp deck).

ids: the part/node/element/curve numbering; curves: fiber force laws, load ramps and
velocity pulses; cartilage_mesh: cartilage layers as wedge solids on the bone mesh;
phases: a protocol's phase time windows and per-phase DOF states.  Each writer only
formats these into its own cards.
"""
