"""The small dog knowledge base shared by the quadruped tests of core and of Blender: six real
MANN clips (2,194 poses at 30 fps), by their file stem in ``quadruped/mann_dog_bvh``.

D1_007_KAN01_001 and D1_009_KAN01_001 are not among them: the tests hold them out.
"""

DOG_KB_CLIPS = (
    "D1_008_KAN01_001",
    "D1_009_KAN01_002",
    "D1_ex01_KAN01_001",
    "D1_010_KAN01_003",
    "D1_010_KAN01_004",
    "D1_045_KAN01_001",
)
