"""Ingest: lazy frame readers for a toss (frame folder or video) and its toss.json."""
