"""Where things are, from any test folder (test/unit/<layer>/, test/graph/)."""
import os

HELPERS = os.path.dirname(os.path.abspath(__file__))  # test/helpers: fci_probe.py, pd_hold_node.py, ...
TEST = os.path.dirname(HELPERS)
REPO = os.path.dirname(TEST)
DATA = os.path.join(TEST, "data")  # golden/ and report/ bags
