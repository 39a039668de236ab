"""The shipped cases, installed with the package as parrbsm.cases (see parrbsm/model/cases.py)."""
