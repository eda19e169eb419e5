"""Runs that put a drive and a host together: the closed loop in one process (simulate), a
bench run against a spawned or present drive (bench), paper 001's identification (identify)."""
