"""The plant side: the paper's 2-DOF plant, the MuJoCo Panda, FCI semantics and the bridge node."""
