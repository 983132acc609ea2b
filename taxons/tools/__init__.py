"""Reading finished runs: reports and their statistics, verification, a repertoire read from
a script (replay, export, goal reaching) and reproducing committed results. Imports
``taxons.run`` and below.
"""
