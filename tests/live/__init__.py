"""Tests against live Zenoh routers and processes (marked `integration`)."""
