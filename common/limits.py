"""Explicit size limits: what a run may read, allocate and record, checked before it starts.

Every limit is a constant here, with the cost it bounds, so that a command refuses an input whose
consequences do not fit (``codegen --dt 1e-8``: a 3e8-sample example recording, 16.8 GB) with a
message naming the value, instead of dying in a MemoryError after minutes.  The checks are done by
:func:`platoon_smo.common.validate.within_limit` before anything is allocated or written.
"""

from __future__ import annotations

__all__ = ["MAX_PARAMS_BYTES", "MAX_SAMPLES", "SAMPLE_BYTES", "MAX_VEHICLES", "MAX_EXAMPLE_SAMPLES",
           "MAX_PROGRAM_STEPS", "MAX_START_STEPS", "MAX_HORIZON", "MAX_HEALTHY_SEEDS", "MAX_SEED",
           "MIN_DT", "MAX_DT", "MAX_EXPR_CHARS", "MAX_EXPR_DEPTH", "MAX_EXPR_EXPONENT", "MAX_EXPR_BITS",
           "MAX_EXPR_DECIMAL_EXPONENT", "MAX_DATA_DEPTH", "MAX_ALPHA", "MAX_MANIFEST_BYTES",
           "MAX_DESIGN_BYTES", "MAX_REPORT_JSON_BYTES", "MAX_SPEC_BYTES", "MAX_ATTACK_MAGNITUDE",
           "MAX_FAULT_SEEDS", "MAX_FAULT_HEALTHY", "MAX_FAULT_SAMPLES", "MAX_LIBRARY_BYTES", "MAX_RUNS_TABLE_BYTES",
           "MAX_CAMPAIGN_RUNS", "MAX_CAMPAIGN_WORKERS"]

#: largest parameter file read (Table 1 is 2.6 kB); a bigger file, a device or a FIFO is refused unread
MAX_PARAMS_BYTES = 1 << 20

#: largest number of samples a closed-loop run may record, ``t_end / dt`` (one run of every
#: scenario keeps ~350 B per sample: measured with ``simulate --t-end 200``, 7 GB at this limit)
MAX_SAMPLES = 20_000_000
#: bytes a closed-loop run keeps per sample (the measurement behind :data:`MAX_SAMPLES`)
SAMPLE_BYTES = 350

#: largest string of cars the compiled loop accepts (sim_driver.c: ``double s[4 * 1024]``)
MAX_VEHICLES = 1024

#: largest synthetic recording ``example_input.csv`` of the deploy bundle (3 s at dt; each row is
#: 7 floats in memory and ~90 B of CSV: 56 MB + 90 MB at this limit, dt = 3 us)
MAX_EXAMPLE_SAMPLES = 1_000_000

#: largest number of steps (horizon / dt) of one attack program (each step adds ~25 variables and
#: ~60 constraints to every LP)
MAX_PROGRAM_STEPS = 10_000
#: largest healthy run before an attack starts, start / dt program steps (one state and one input
#: vector of floats each: ~100 B per step)
MAX_START_STEPS = 1_000_000

#: longest validity horizon [s] of the e1 bound (11.6 days): the bound grows with the horizon (A11
#: has eigenvalues on the imaginary axis) and its evaluation overflows to inf far beyond this
MAX_HORIZON = 1e6

#: most seeds of the healthy no-false-alarm check (each is one more full closed-loop run)
MAX_HEALTHY_SEEDS = 100

#: noise seeds are integers in [0, MAX_SEED): the generators take 64 bits, and a larger seed would
#: silently alias a smaller one (2**64 + 1 would be seed 1)
MAX_SEED = 2 ** 63

#: the range of every sample time dt [s] (observer, plant, bundle): the SMO needs a small one,
#: and below MIN_DT a second of simulation is a million samples
MIN_DT = 1e-6
MAX_DT = 0.1

#: longest expression string of a data file (an entry of a model file, of a design file's exact T):
#: Table 1's longest is 40 characters, the exact T's entries are short rationals
MAX_EXPR_CHARS = 4096
#: deepest nesting of parentheses, signs and powers in one expression (each level is one frame of the
#: recursive-descent parser: far below Python's recursion limit)
MAX_EXPR_DEPTH = 64
#: largest |n| of an integer power x**n in an expression, also after sympy folds (x**a)**b into x**(a b):
#: the model's matrices need squares; ``9**9**9**9`` would never finish
MAX_EXPR_EXPONENT = 64
#: largest exact number in an expression, in bits of its numerator or denominator (~1230 decimal digits),
#: checked before each operation's result can grow past it
MAX_EXPR_BITS = 4096
#: largest |e| of a number's decimal exponent (``1e-400``); a float spans 1e-324 .. 1e308
MAX_EXPR_DECIMAL_EXPONENT = 400

#: deepest nesting of arrays and tables/objects in a JSON or TOML input file (a manifest has 4 levels, a
#: campaign spec 3): a deeper one is refused before Python's recursion limit turns it into a traceback
MAX_DATA_DEPTH = 64

#: largest decay rate alpha [1/s] of option (b)'s stabilised modes (``--alpha``, a design file's ``alpha``):
#: 1e3 /s is solved and verified (the default is 1); 1e308 overflowed the LMI's data to inf
MAX_ALPHA = 1e3

#: largest manifest.json read (a report's manifest is ~20 kB, a campaign's ~1 kB)
MAX_MANIFEST_BYTES = 16 << 20
#: largest design.json read (the chosen design's is ~15 kB)
MAX_DESIGN_BYTES = 4 << 20
#: largest result JSON a later command reads back (claims.json ~1 MB, attack_summary.json, faults.json)
MAX_REPORT_JSON_BYTES = 64 << 20
#: largest campaign spec read (the paper's campaign is 5 kB)
MAX_SPEC_BYTES = 1 << 20
#: largest |magnitude| of a campaign attack: a step in its channel's unit (m, m/s, m/s^2) or the scale of
#: Sec. VI's constructions (1 = the paper's); the bounds of [bounds] go to 1e6 too.  1e308 overflowed
#: the figures to inf after the data were written
MAX_ATTACK_MAGNITUDE = 1e6

#: most seeds per case of the fault-injection matrix (``faults --seeds``; the report runs 3)
MAX_FAULT_SEEDS = 1000
#: most healthy recordings of the fault matrix (``faults --healthy``; the report runs 1000)
MAX_FAULT_HEALTHY = 100_000
#: most samples of one fault matrix, cases x seeds x t_end / dt + healthy x healthy_t_end / dt (the report's is
#: ~2e8, about a minute of the compiled loop; this is ~50 times that)
MAX_FAULT_SAMPLES = 10_000_000_000

#: largest cached compiled library loaded (libsimloop.so is ~100 kB); a bigger one, a FIFO or a device is rebuilt
MAX_LIBRARY_BYTES = 256 << 20
#: largest campaign run table read (runs.parquet or a part; ~40 B a run compressed, 5e6 runs at most)
MAX_RUNS_TABLE_BYTES = 4 << 30

#: largest number of runs one campaign spec may plan (the run table is held in memory: ~200 B a run)
MAX_CAMPAIGN_RUNS = 5_000_000
#: most workers of a campaign's local cluster (``--workers``; one single-threaded worker per CPU by default)
MAX_CAMPAIGN_WORKERS = 512
