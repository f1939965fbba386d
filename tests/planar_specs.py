"""Planar test chains shared by the fk and Jacobian tests (data only, no side effects)."""

# R/P mixes with offsets and base poses; "PPRRP" has a zero-length link
PLANAR_SPECS = {
    "RRR": dict(lengths=[1.0, 0.8, 0.5], joints="RRR"),
    "RPR": dict(lengths=[0.7, 0.3, 0.4], joints="RPR", offsets=[0.2, -0.6, 0.1]),
    "PRP": dict(
        lengths=[0.5, 1.2, 0.2], joints="PRP", offsets=[1.0, 0.0, -0.4], base=[0.3, -1.0, 0.7]
    ),
    "PPRRP": dict(
        lengths=[0.0, 0.6, 0.9, 0.3, 0.25],
        joints="PPRRP",
        offsets=[0.0, 1.5707963, -0.3, 0.2, 0.9],
        base=[-0.5, 0.25, -2.0],
    ),
}
