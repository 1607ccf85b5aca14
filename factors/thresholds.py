"""Every threshold behind a verdict the estimator prints, named once (docs/estimator.md, "Verdicts").

A verdict (converged, usable, changed, supported, outlier) is a classifier; its
false-alarm and miss rates are measured by ``subcal bench verdicts``
(BENCHMARKS.md, "verdicts"). Values that a user may reasonably change are
options (:class:`factors.options.CalibrationOptions`), with the defaults here;
the rest are fixed here with the reason for their value. Units: whitened
residuals are dimensionless (unit variance on clean data); ratios are of 1-sigma
values unless said otherwise.
"""

from __future__ import annotations

# --- robust weights (factors.solve.robust) ----------------------------------------------------------------------------
# Huber's textbook 95 %-efficiency constant, per whitened component.
HUBER_K = 1.345
# Tukey's biweight only decides which components to reject (beyond c); 3.5 costs a clean component a
# rejection probability of 4.7e-4 and catches impulses of 5 sigma (measured in factors.solve.robust's docstring).
TUKEY_C = 3.5
# 6-D Huber acts on the whitened norm, chi(6)-distributed on clean data (mean 2.35): a 1-D threshold would
# down-weight most clean samples. sqrt(scipy.stats.chi2.ppf(0.95, 6)), a literal so that the CLI does not
# import scipy.stats (tested).
HUBER_6D_K = 3.54846265920102
# A sample whose whitened 6-D norm exceeds sqrt(chi2.ppf(0.999, 6)) is flagged as an outlier (tested).
OUTLIER_NORM_6D = 4.738960274662083
# Times the kept set is decided again after a solve moved components across the Tukey threshold.
MAX_RESELECTIONS = 5
# Tukey, kept set and variance-component rounds while learning the noise.
MAX_NOISE_ROUNDS = 8
NOISE_ROUND_ITERATIONS = 1  # LM iterations of a solve between two noise rounds: one Gauss-Newton step from the
# previous solution leaves ~1e-3 sigma; the variance-component step needs far less than its 0.1 % settling

# --- the Gauss-Newton / IRLS kernel (factors.solve.gauss_newton) ------------------------------------------------------
# A step below this (mm, rad, dimensionless) ends a solve as converged.
STEP_TOL = 1e-6
# The estimate is called converged when the Gauss-Newton step still left at it is below this many posterior
# standard deviations (sqrt(g^T H^-1 g)): nothing a user could see in any derived figure.
OPTIMALITY_SIGMA = 1e-3
# A step that raises the cost by more than this share of it is refused (rounding stays below it).
COST_INCREASE_TOL = 1e-10

# --- noise learned from the data (factors.solve.noise) ----------------------------------------------------------------
MAD_TO_SIGMA = 1.4826  # sigma of Gaussian data per median absolute deviation
# A group needs this much redundancy (tr(R C_g), about the number of redundant components) to learn its sigma;
# below it the declared sigma is used unchecked, and the result says so.
MIN_REDUNDANCY = 10.0
# Estimated and declared sigma differing by more than this share: a warning.
NOISE_DIFFERENCE_WARNING = 0.3
# Scales that move by less than this share per round are settled.
NOISE_SETTLED = 1e-3
# The learned sigma stays within this range of the declared one (beyond it the data say nothing sane about the
# noise: noise-free, degenerate or absurd input); hitting the limit is a warning.
NOISE_RATIO_RANGE = (1e-2, 1e2)

# --- the quality gate (factors.solve.quality) -------------------------------------------------------------------------
# Noise estimated above this many times the declared: data worse than the model claims (a reason). Below the
# lower value the data are better than declared: a warning, the learned noise is used.
PLAUSIBLE_NOISE_RATIO = (0.1, 10.0)
# With the declared noise kept (estimate_noise false), residuals outside this range of the declared noise
# (sqrt of the variance factor) mean the declared noise does not fit the data (a reason): the covariance, the
# outlier threshold and the weight of the priors would all be wrong by that factor.
DECLARED_NOISE_FIT = (1.0 / 3.0, 3.0)
# Rejected share of pose components above which a warning is given (the gate's limit is an option,
# ``max_rejected_share``, default below).
REJECTED_WARNING_SHARE = 0.25
MAX_REJECTED_SHARE = 0.2
# Fewer redundant observations (kept components minus free unknowns) than this: outliers cannot be detected,
# the noise cannot be learned and the fit's residuals cannot check the accuracy (a warning).
MIN_REDUNDANT_OBSERVATIONS = 10
# Poses the nominal model fits to within this (mm, every leg of most samples) were computed from the commands,
# not measured: a real instrument's noise is orders of magnitude above it.
COMPUTED_POSE_MM = 1e-6
COMPUTED_SHARE = 0.5

# --- input checks (factors.solve.checks) ------------------------------------------------------------------------------
# A measured pose may lie outside the declared workspace by noise and parameter errors; beyond this share of
# the half range (plus a floor) it was not commanded there.
WORKSPACE_MARGIN = 0.1
# Poses read in another unit (radians, metres) must fit the nominal at least 1 / UNIT_RATIO times better to be
# called a unit mistake: refused before the solve, named as the likely cause by the gate.
UNIT_RATIO = 0.2
# The unit check runs when the nominal misfits by more than this many leg-noise sigmas.
UNIT_CHECK_SIGMA = 10.0

# --- identifiability (factors.solve.identifiability) ------------------------------------------------------------------
RANK_TOL = 1e-8  # relative singular value below which a combination is unidentifiable
WEAK_TOL = 1e-4  # ... below which it is identifiable but hardly (a warning)
CORRELATION_WARNING = 0.9

# --- condition terms (factors.terms.fit) -------------------------------------------------------------------
TERM_TEST_LEVEL = 0.01  # default p-value below which a term is supported (option term_test_level)
COLLINEAR_R2 = 0.9  # warn above this share of temperature explained by elevation
MIN_ELEVATION_SPAN_DEG = 10.0  # below it gravity is weakly determined: warned
# the backlash term: samples each leg needs approached from each side (fewer: k_i is not told from dl_i)
MIN_APPROACHES_PER_SIDE = 3
# terms "auto" fits a leg term (or the scale errors) only when its leg-space test on the best condition
# candidate's residuals has a p-value below this screening level (a loose level: a screen, not the verdict)
LEG_TERM_SCREEN_P = 0.05

# --- drift (factors.drift.compare) --------------------------------------------------------------------------------
FAMILY_ALPHA = 0.05  # single parameters (Bonferroni) and a single leg's change are tested at this level
# The joint test of the commands: "significant" below this p-value. Not 5 %: the robust pipeline's covariance
# (noise learned from ~130 redundant components per group) is ~5 % optimistic in variance, which made a 5 % test
# call an unchanged machine changed in 8-9 % of 100 paper-preset pairs (2-3 % at 1 %; BENCHMARKS.md "verdicts").
DRIFT_ALPHA = 0.01
REST_ALPHA = 0.01  # what a single leg's change leaves must be consistent with no change at this level
RELATIVE_RANK_TOL = 1e-10  # directions of the difference's covariance kept in the test

# --- accuracy and adequacy (factors.accuracy.adequacy) -------------------------------------------------------------
# The structure tests and the cross-validation are one family: significant below ADEQUACY_LEVEL divided by the
# number of tests run (Bonferroni), so that an adequate model is called inadequate in about 1 % of calibrations
# (measured: BENCHMARKS.md "adequacy").
ADEQUACY_LEVEL = 0.01
# Workspace poses and parameter draws behind the covariance's predicted command error.
ACCURACY_POSES = 200
ACCURACY_DRAWS = 200
# The model error cross-validation estimates widens the prediction by its excess over this many standard errors
# (a noisy estimate of zero must not inflate the claim for an adequate model).
WIDEN_SE = 1.0
# A held-out session does not support the predicted accuracy when its chi-square test (noise and predicted model
# error) is significant at this level; a held-out pose is an outlier of its set at this level over the poses
# (factors.accuracy.held_out; measured: BENCHMARKS.md "held-out evidence").
HELD_OUT_LEVEL = 0.01
# Below this share of kept pose components the checks do not speak for the model (model_adequate null).
MIN_CHECKED_SHARE = 0.5

# --- live campaigns (factors.live.campaign) ---------------------------------------------------------------------
# A campaign judges the target (reached, or beyond max_poses) only once the kept samples carry this many redundant
# observations: the learned noise is then known to about 1 / sqrt(2 * 30) = 13 % (a campaign whose noise is twice
# the declared must not stop on the declared noise's promise). Measured: BENCHMARKS.md "campaign".
LIVE_NOISE_REDUNDANCY = 30
# "The target is below what this noise allows" extrapolates the information per pose to max_poses; it is judged from
# this redundancy on (about 24 poses): measured, a 13-pose campaign with 5 spoiled readings stopped falsely with 30.
LIVE_FLOOR_REDUNDANCY = 100
# The target is judged on the prediction with the learned noise at its one-sided upper confidence limit of this
# level (variance factor times redundancy / chi2 quantile): a noise learned from few observations that happens to
# come out low must not stop a campaign early.
LIVE_NOISE_CONFIDENCE = 0.9
# ... and, at that noise, one calibration's mean command error (a draw from the covariance) within this many
# times the target with this probability (the campaign contract: docs/live-campaign.md).
LIVE_TARGET_SLACK = 1.25
LIVE_TARGET_PROBABILITY = 0.9
# A new sample whose deletion statistic exceeds this chi-square(6) quantile is suspect: the answer to its
# measurement asks for its pose again (beyond OUTLIER_NORM_6D ** 2 it is also left out of the estimate). 0.95: a
# 5-sigma reading is asked again in most cases at the cost of re-measuring 5 % of good poses (measured:
# BENCHMARKS.md "campaign").
LIVE_SUSPECT_LEVEL = 0.95

# --- the drift test's workspace commands (factors.drift.compare) -------------------------------------------------
# Workspace poses at which two calibrations' commands are compared, and covariance draws behind its predicted
# command error. More draws than the accuracy block's ACCURACY_DRAWS: "changed" compares two noisy figures.
DRIFT_POSES = 200
DRIFT_DRAWS = 500

# --- accuracy checks' internals (factors.accuracy) ---------------------------------------------------------------
K_FOLDS = 5  # k-fold cross-validation in sample order when there is a single session
# An unknown keeping less than this share of its data information without the fold is held at the solution.
HELD_SHARE = 1e-6
# Share of a (unit-norm) candidate direction the model's unknowns must leave unabsorbed for a structure test to
# use it (below it the test has no power).
MIN_UNABSORBED = 1e-3
# Legs warming and a pose drift, each tested beyond the other: "needed beyond the other" below this p-value. Not the
# family's Bonferroni level: this only attributes what the family already found (docs/estimator.md, "Adequacy").
TELL_APART_P = 0.05
# The lead screws' leads the pitch test tries when none is declared (one test, Bonferroni within): the standard
# ball-screw leads of 1-12 mm (ISO 3408). A lead off the grid is found only when declared (options.pitch_lead_mm).
PITCH_LEADS_MM = (1.0, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0)

# --- numerical tolerances of the kernels (factors.solve, factors.problem, factors.result) -------------------------
MAX_HALVINGS = 4  # a Gauss-Newton step that raises the cost is halved at most this often
# Relative singular value below which a least-squares solve or covariance treats a direction as singular: a few
# hundred times double precision, so that only exact degeneracy (a gauge, a tie) is cut.
LSTSQ_RCOND = 1e-14
# Relative slack of comparisons that must not flip on rounding (a ratio at its limit, a fit that is exact, two
# residual vectors that are the same): far above double precision, far below any physical effect.
ROUNDING = 1e-9
DIVISION_FLOOR = 1e-300  # guards a division by a norm or a variance that may be exactly zero
WEIGHT_FLOOR = 1e-12  # a whitening eigenvalue kept at least this share of the largest (a degenerate pose noise)
GAUGE_SIGMA_MM = 1e-3  # 1-sigma with which the gauge and tie rows are held at zero
# Step tolerance of the Huber stage: looser while the noise is still being learned (the scale moves), then tight.
HUBER_TOL_LEARNING = 1e-4
HUBER_TOL = 1e-6
REGISTRATION_TOL = 1e-10  # step tolerance of re-registration (six pose unknowns: cheap to converge tightly)
# Two poses coincide (a held-out sample that is one of the calibration's own) when they agree to 1e-6 mm in
# position and 1e-9 rad in angle: re-uploads of the same measurements are caught, new ones never coincide.
# Written as the scale of the rounding (per mm, per rad).
SAME_POSE_SCALE = (1e6, 1e6, 1e6, 1e9, 1e9, 1e9)

# --- collimation models (factors.collimation) ----------------------------------------------------------------------
# A row whose squared standardised residuals, summed over its axes, pass the chi-square quantile of this survival
# (df = the axes) is a bad wavefront solution: one in a thousand clean rows is set aside (measured by bench
# collimation); a bad solution spoils several axes at once, so the row goes whole.
COLLIMATION_OUTLIER_SURVIVAL = 1e-3
# |correlation| of temperature and time over the kept rows beyond which the temperature coefficient cannot be told
# from a drift in time (the answer says so and widens the prediction by the two readings' disagreement).
CONFOUNDING_R = 0.8
# An axis's adequacy tests (lag-1 autocorrelation, cross-validation chi-square) fail below this p-value, shared by
# the tests and axes (Bonferroni).
COLLIMATION_ADEQUACY_P = 0.01
COLLIMATION_FOLDS = 5  # contiguous blocks in time order: a drift is not hidden by interleaving
COLLIMATION_MIN_EXTRA_ROWS = 3  # rows beyond the number of terms an axis fit needs
COLLIMATION_MIN_ELEVATION_SPAN_DEG = 5.0  # below it sin(el), cos(el) and 1 are not told apart
COLLIMATION_MIN_TEMPERATURE_SPAN_C = 0.5  # below it the T term is not estimated (auto) or refused (asked for)

# --- what the machine adds (factors.accuracy.repeatability) ---------------------------------------------------------
# The learned pose noise exceeds the declared when its variance ratio passes chi2(r) / r at this survival (r: the
# group's redundancy): below it the difference is the estimate's own sampling error.
EXCESS_LEVEL = 0.01

# The stroke spline's priors (factors.terms.smoothness), when the options do not declare them: the evidence is
# maximised over this many log-spaced sigmas of each between these bounds (mm; the lower holds a part at zero), and
# the spline part is kept when its Bayes factor over the quadratic exceeds this ("strong": Kass & Raftery, 1995)
STROKE_SMOOTHNESS_RANGE_MM = (1e-4, 1.0)
STROKE_SMOOTHNESS_GRID = 41
STROKE_SPLINE_BAYES_FACTOR = 20.0
