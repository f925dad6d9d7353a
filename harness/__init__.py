"""Validation harness: renders scenes in our renderer and in Mitsuba 3 under matched
configurations and reports, with statistics, where and by how much they differ."""
