"""muscle-redundancy: the muscle redundancy problem with activation and contraction dynamics.

De Groote, Kinney, Rao & Fregly (2016), solved by direct collocation with CasADi and IPOPT.
"""

__version__ = "0.1.0"
