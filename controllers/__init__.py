"""Control framework and motion controllers of the thesis (chapters 3.4-5).

Reference filter, differential inverse kinematics, thrust allocation and the
AIDC, adaptive super-twisting and NRAC controllers land here (issue 3);
interaction controllers follow (issue 5).
"""
