"""What a trained policy does, as data: recording episodes (:mod:`.rollout`), gait analysis as
pure functions (:mod:`.gait`) and video (:mod:`.video`).  The figures are drawn by the scripts
in ``analysis/`` (``plot_gaits.py``, ``plot_training.py``, ``video.py``)."""
