"""Scripted demonstrators standing in for teleoperation, recording in the robomimic/LIBERO HDF5 layout."""
