"""How fl-swarm is started: the ``fl-swarm`` command line (training in process or through the
ROS graph, evaluation, comparison, the paper's experiment), the graph's node set shared with the
launch files, and the bring-up profiles in ``config/``. It holds no learning maths and no
simulator: those live in fl_swarm_agent, fl_swarm_aggregator and fl_swarm_sim."""
