"""A girder continuous over three spans (24 + 32 + 24 m) as an OpenSeesPy model.

The girder rests on four rigid supports: the two abutments and two piers whose tops do not
move. At every support the vertical and lateral displacements and the twist are tied to the
ground and the bending rotations are free; the longitudinal displacement is tied at the first
support only (one fixed bearing, the others slide). No overhangs. A span is 16 elastic beam
elements with consistent mass. Units SI.

Run by ``pemvbi bridge from-opensees docs/examples/opensees_continuous_girder.py --out DIR``;
the case that reads its modal file describes the same girder:
``bridge.span_lengths = [24, 32, 24]``, ``bridge.continuity = "continuous"``,
``bridge.overhang = 0``, ``bridge.gap = 0``.
"""

import openseespy.opensees as ops

SPANS = (24.0, 32.0, 24.0)
ELEMENTS_PER_SPAN = 16
EI_VERTICAL, EI_LATERAL, GJ, EA = 4.0e11, 5.0e12, 4.0e11, 3.2e11   # N m^2, N m^2, N m^2, N
MASS, TORSIONAL_MASS = 42000.0, 6.0e5                              # kg/m, kg m^2/m

ops.wipe()
ops.model("basic", "-ndm", 3, "-ndf", 6)
ops.geomTransf("Linear", 1, 0.0, 0.0, 1.0)   # along x: local z = global z

# A = 1 m^2, so that the consistent torsional mass MASS * J / A is TORSIONAL_MASS
A, J = 1.0, TORSIONAL_MASS / MASS
E, G = EA / A, GJ / J
xs, supports = [0.0], [0.0]
for L in SPANS:
    start = supports[-1]
    xs += [start + L * i / ELEMENTS_PER_SPAN for i in range(1, ELEMENTS_PER_SPAN + 1)]
    supports.append(start + L)
nodes = []
for tag, x in enumerate(xs, start=1):
    ops.node(tag, x, 0.0, 0.0)
    nodes.append(tag)
for a, b in zip(nodes[:-1], nodes[1:]):
    ops.element("elasticBeamColumn", a, a, b, A, E, G, J, EI_VERTICAL / E, EI_LATERAL / E, 1,
                "-mass", MASS, "-cMass")
for k, x in enumerate(supports):
    node = nodes[k * ELEMENTS_PER_SPAN]
    ops.fix(node, 1 if k == 0 else 0, 1, 1, 1, 0, 0)

DECK_NODES = [nodes]
BEARINGS = list(zip(supports[:-1], supports[1:]))
