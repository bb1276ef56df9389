"""Capture: the two photos of a pair, their EXIF, the phone's profile and capture.json's camera metadata."""
