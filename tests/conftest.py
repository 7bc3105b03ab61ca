"""Shared by every test folder: this file puts tests/ on sys.path (pytest's prepend import
mode), so that test modules import the helpers beside it, e.g. `from hand_worlds import
hand_world`."""
