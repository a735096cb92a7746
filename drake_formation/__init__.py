"""drake_formation: synchronized formation control of mobile robots in Drake.

A model of D. Sun, C. Wang, W. Shang, G. Feng, "A Synchronization Approach to
Trajectory Tracking of Multiple Mobile Robots While Maintaining Time-Varying
Formations", IEEE Trans. Robotics 25(5):1074-1086, 2009.

Typical use::

    from drake_formation.scenario import load_scenario
    from drake_formation.run import simulate

    result = simulate(load_scenario(name="paper_sync"))
"""

__version__ = "0.1.0"
