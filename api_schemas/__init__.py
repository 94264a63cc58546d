"""Pydantic models shared by the HTTP service (app/) and the workers (workers/)."""
