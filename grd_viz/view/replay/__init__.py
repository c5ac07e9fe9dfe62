"""``grd-viz replay``: a trained policy rolled out, every step streamed to Rerun beside the
offscreen-rendered MuJoCo frame: the paper's Figure A1, alive.

Timelines: ``step`` (global over the replay, so episodes never overwrite each other) and
``episode_step``. Entities (``<k>`` = episode index):

``camera``                              the rendered frame, JPEG
``reward/ep<k>/grounded``               the env's dense reward r_t
``reward/ep<k>/redistributed``          phi_rew(greedy masks) r~_t (and ``redistributed_<name>``
                                        for each ``--compare`` checkpoint with a reward model)
``return/ep<k>/{grounded,redistributed}``  their running sums; ``return/ep<k>/delayed`` the
                                        delayed return R at the episode's last step
``parents/<quantity>/ep<k>``            the reward-parent state dims, one labelled series each, one
                                        entity (and plot) per physical quantity (angles, velocities, ...)
``action/ep<k>``                        the actions, one labelled series each
``contribution/ep<k>``                  gradient x input of r~ per reward parent (state dims, then
                                        actions), one labelled series each
``dynamics/<dim>/ep<k>``                with ``--dynamics``: phi_dyn's one-step prediction of each
                                        state dim: the actual s_{t+1},
                                        the mixture mean, mean -+ 2 std, and the state imagined
                                        ``--imagine H`` steps ahead from each real s_{kH} (GRD only)
``dynamics/summary``                    per dim: NLL, RMSE, the share of s_{t+1} inside the band
``reward/ep<k>/edited``, ``return/ep<k>/edited``  with ``--cut`` / ``--add`` / ``--set``: r~ of
                                        the edited model, and ``edited`` in each dynamics entity
``imagination/reward/ep<k>``            with ``--dynamics``: r~ on the real states and on the imagined ones
``summary``                             per-episode return, sum r~, corr, mse (timeline ``episode``)
``graph``, ``graph_view``               the learned causal graph (static): its structure (GraphNodes /
                                        GraphEdges) and its drawing (Points2D, Arrows2D by P(edge)), the
                                        reward and its ancestors as ``grd-viz graph`` draws them
``scene/...``                           with ``--scene3d``: geoms once, body poses per step

Scalars are sent in columns every ``CHUNK`` steps (cheap); frames are logged as they render.
A group of series (parents, actions, contributions) is one entity with a scalar batch per row:
with one entity per series, every flush would write one Rerun chunk per series, each with its own
overhead (``bench/replay.py`` measures the file).

The package, by part (only ``options`` imports no rerun, so the command line's parser needs none):

- ``options``   :class:`ReplayOptions`, what a replay does (the flags' defaults).
- ``run``       :class:`Replay`: set up once, each episode streamed, torn down; :func:`replay`.
- ``layout``    the viewer's blueprint: the frame and the graph, Figure A1, the tabs.
- ``streams``   scalars sent as columns, the 3D scene, frames as JPEG.
- ``dynamics``  what the learned model believes, logged beside each step (--dynamics, edits).
"""
