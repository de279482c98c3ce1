"""The commands: ``replay`` (``gomp_replay``), ``demo`` (``make demo``), ``bench`` (``make bench``), ``soak``
(``make soak``) and ``plots``. May import every other layer (``test/test_layout.py``)."""
