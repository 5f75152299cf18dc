"""Identification of friction and gravity on the arm: the program that moves it
(:mod:`.program`, the same offline and through the graph) and the fits of what it
recorded (:mod:`.fit`). May import control, model and the kernel."""

#: What ``twolink identify`` can identify (``--what``): eq. (42) friction per joint and
#: side, the gravity moments, the inertial base parameters.
WHAT = ('friction', 'gravity', 'inertia')
