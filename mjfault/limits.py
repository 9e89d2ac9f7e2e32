"""The documented resource limits (README, "Limits") in one place.

Every input that decides how much is allocated or how long something recurses is checked
against one of these before the allocation: a run's arrays, a road table, a formula, a
scenario file, a recording's declared sizes. A leaf module: it imports nothing of mjfault.
"""

MAX_CONTROL_STEPS = 10_000_000  # duration / control_dt
MAX_PHYSICS_STEPS = 1_000_000_000  # duration / physics_dt (~3 h at 1e5 steps/s)
MAX_RUN_BYTES = 4 * 2**30  # the arrays one run holds in memory
MAX_SEED = 2**63 - 1  # what every reader of a run's files accepts
# MuJoCo flags |qacc|, |qvel| above 1e10 as a divergence; the nominal plant, the inputs and the
# estimates are held to the same bound
DIVERGENCE_BOUND = 1e10

MAX_TOML_DEPTH = 32  # nested tables / arrays in a scenario file or a --set value
MAX_TOML_BYTES = 1_000_000

MAX_EXPRESSION_LENGTH = 2000  # characters
MAX_EXPRESSION_DEPTH = 40  # nested brackets
MAX_EXPRESSION_OPERATORS = 200  # + - * / (a chain of them is a tree as deep)

MAX_ROAD_SAMPLES = 20_000_000  # fine-grid samples of a road table (160 MB of float64)

MAX_RECORDED_STEPS = MAX_CONTROL_STEPS + 1  # samples of a recording (n = steps + 1)
MAX_CHANNELS = 10_000  # names in one list of a recording's meta
MAX_NAME_LENGTH = 200  # characters of one channel name
