"""Motion sources: mocap file readers and their mapping onto SMPL's 24 joints."""
