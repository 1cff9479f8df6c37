"""Interop with the LiDAR place-recognition ecosystem: a protocol's cells exported in the layouts
PointNetVLAD, MinkLoc3Dv2 and their descendants read (`vinebench export`), and descriptors
computed elsewhere read back for scoring (`vinebench run --method precomputed`)."""
