"""rerun recordings of a run: ``STORE/run.rrd``, on a ``generation`` timeline.

Entity paths (and what the default blueprint shows):

- ``metrics/coverage``, ``metrics/archive_size``, ``metrics/evaluations``,
  ``metrics/ae_loss`` (scalars; the loss at training generations only, and under
  ``metrics/ae_loss/jump`` the trainings whose loss rose over 3x, under
  ``metrics/ae_loss/undone`` those the divergence guard undid): one plot each but the
  evaluations';
- ``selection/novelty/{mean,max}``, ``selection/surprise/{mean,max}`` (the population's; the
  surprise in the generations that select by it, the only ones that compute it), a plot each,
  and ``selection/metric`` (0 novelty, 1 surprise, 2 random) drawn as points;
- ``world/map`` (the environment's picture in ground-truth units: the maze's walls, or the
  arena's outline), ``world/axes`` (labelled x and y arrows on two edges and the bounds' corners),
  ``world/start`` (where the robot or the object starts, labelled), ``world/repertoire``
  (every archived policy's ground-truth (x, y), points of a radius of 1/150 of the bounds'
  span, coloured by their direction from the start, dark near it) and ``world/coverage`` (the
  coverage grid, reached cells in see-through green, scaled onto the map): the "repertoire"
  and "coverage grid" views, each over the map and axes, fitted to the bounds, y down on the
  maze and up elsewhere, as the frames show it;
- ``latent/pca``: the archive's outcome descriptors projected on their first two principal
  components (re-fitted each time: after a training the space itself changes), in the
  repertoire's colours, and ``latent/spread``: each descriptor dimension's std / (|mean| +
  std) across the archive (``latent/spread/code``), and a grey bar of 1 after them that fixes
  the chart's scale (``latent/spread/scale``; a collapsed code shows as bars near 0, which the
  projection hides);
- ``frames/comparison``: the first few final frames of the generation's population (top row)
  above the autoencoder's reconstructions of them (bottom row; methods with an autoencoder);
- ``notes``: what the panels mean for this run's method (NT's network never trains).

Scalars are logged every generation; the archive, the projection, the grid and the frames every
``every`` generations (10) and at the last one, which keeps a 1000-generation recording small
and the cost per generation low (``benchmarks/recording_overhead.py`` measures it).

A resumed run writes ``STORE/run-2.rrd``, ``run-3.rrd``, ... with the same recording id, so
``rerun STORE/*.rrd`` opens one recording whose timeline runs on from where the first stopped
(a run killed mid-generation may have logged its last generation twice: the later wins).

The package: :mod:`.recorder` (the :class:`Recorder` a run logs to), :mod:`.blueprint` (the
layout), :mod:`.world` (the ground truth's picture, shared with :mod:`.replay`, a replayed
policy's recording) and :mod:`.files` (the files, rerun's import, the footer of a recording cut
short). The viewer that opens them is :mod:`taxons.tools.view`.
"""

from taxons.io.recording.blueprint import axes_words, blueprint, known_bounds
from taxons.io.recording.files import (
    finalise_recordings,
    flush_recording,
    import_rerun,
    recording_path,
    recordings_of,
)
from taxons.io.recording.recorder import (
    SNAPSHOT_EVERY,
    Recorder,
    is_snapshot,
    snapshot_shown,
    world_panels_note,
)
from taxons.io.recording.replay import write_replay
from taxons.io.recording.world import direction_colours, log_world, relative_spread

__all__ = [
    "SNAPSHOT_EVERY",
    "Recorder",
    "axes_words",
    "blueprint",
    "direction_colours",
    "finalise_recordings",
    "flush_recording",
    "import_rerun",
    "is_snapshot",
    "known_bounds",
    "log_world",
    "recording_path",
    "recordings_of",
    "relative_spread",
    "snapshot_shown",
    "world_panels_note",
    "write_replay",
]
