"""Unit tests of the room of the same path."""
