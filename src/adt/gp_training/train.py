"""The library function behind ``adt train``: gather, split, fit, validate, export."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from adt.gp_training.calibration import calibrate_kernel
from adt.gp_training.compact import compact_variance
from adt.gp_training.data import SideslipData, gather
from adt.gp_training.export import KernelData
from adt.gp_training.model import SideslipGP
from adt.gp_training.settings import GpSettings
from adt.gp_training.validation import Split, ValidationResult, split_rows, validate_samples


@dataclass(frozen=True)
class TrainResult:
    """A fitted model, its kernel data and its metrics on train and held-out rows."""

    model: SideslipGP
    kernel: KernelData
    train_metrics: ValidationResult
    test_metrics: ValidationResult
    split: Split | None  # None when validated on separate datasets


def train_model(
    data: SideslipData | Sequence[SideslipData],
    settings: GpSettings | None = None,
    *,
    validate_on: SideslipData | Sequence[SideslipData] | None = None,
    test_fraction: float = 0.25,
    plot_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> TrainResult:
    """Fit the sideslip GP on ``data`` and validate it on held-out rows.

    Parameters
    ----------
    data
        One or more datasets (:class:`SideslipData`: ``adt.pipeline.load_dataset``'s result
        or an :class:`ArrayDataset`) with phi [rad], omega [rad/s], vx [m/s] and the alpha
        labels [rad].
    settings
        The GP's settings (method, hyperparameters, row budget); default :class:`GpSettings`.
    validate_on
        Datasets to validate on; the model is then fitted on all of ``data``. Without it the
        rows are split by segment (time block for a single segment, see :func:`split_rows`).
    test_fraction
        The held-out share of the rows when ``validate_on`` is not given.
    plot_dir
        A folder for the validation plots, if wanted.
    progress
        Gets one line per stage.

    Returns
    -------
    TrainResult
        The fitted model, its kernel data (``result.kernel``; ``.runtime()`` is the numpy
        runtime) and the held-out metrics (``result.test_metrics``).

    Notes
    -----
    The split and the label source are recorded in the kernel data's metadata. The
    variance factor is made compact for the truck
    (:func:`~adt.gp_training.compact.compact_variance`; ``kernel.json``'s
    ``variance_factor`` says how), then the predictive std is calibrated and the training
    domain measured on the held-out rows
    (:func:`~adt.gp_training.calibration.calibrate_kernel`; ``kernel.json``'s
    ``calibration`` says how), so the held-out ``calibration_95`` is in-sample for that fit.

    Examples
    --------
    >>> from adt.gp_training import GpSettings, train_model
    >>> from adt.gp_training.synthetic import synthetic_dataset
    >>> result = train_model(synthetic_dataset(800, seed=0), GpSettings(max_points=200))
    >>> result.test_metrics.alpha_mae_deg < result.test_metrics.zero.alpha.mean_deg
    True
    >>> runtime = result.kernel.runtime()  # the numpy runtime the truck runs
    """
    say = progress or (lambda _line: None)
    s = settings if settings is not None else GpSettings()
    say("reading the datasets")
    samples = gather(data, s.labels)
    split: Split | None = None
    if validate_on is None:
        split = split_rows(samples, test_fraction, s.seed)
        train, test = samples.take(split.train), samples.take(split.test)
    else:
        train = samples
        test = gather(validate_on, train.label_source if s.labels is None else s.labels)
    say(f"fitting the sideslip GP ({s.method}, {s.hyperparameters}) on {len(train)} rows")
    model = SideslipGP(s).fit_samples(train)
    kernel = calibrate_kernel(compact_variance(model.export(), train.z), test, train)
    cal = kernel.metadata["calibration"]
    if "skipped" in cal:
        say(f"std not calibrated: {cal['skipped']}")
    else:
        say(f"calibrated the std on {cal['rows']} held-out rows: 95 % band holds "
            f"{_pct(cal['coverage_95_raw'])} raw, {_pct(cal['coverage_95'])} calibrated; "
            f"{_pct(cal['outside_share_held_out'])} of them outside the domain")
    say(f"validating on {len(test)} held-out rows")
    runtime = kernel.runtime()
    train_metrics = validate_samples(runtime, train, max_std_rows=2000)
    test_metrics = validate_samples(runtime, test, plot_dir=plot_dir, train=train)
    meta = dict(kernel.metadata)
    meta["validation"] = {
        "split": split.how if split else "datasets",
        "test_segments": list(split.test_groups) if split else list(test.groups),
        "test_metrics": test_metrics.model_dump(exclude={"plots"}),
    }
    return TrainResult(model, KernelData(kernel.arrays, meta), train_metrics, test_metrics, split)


def _pct(share: float | None) -> str:
    return "-" if share is None else f"{100.0 * share:.1f} %"
