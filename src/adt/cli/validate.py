"""``adt validate``: open-loop check of a registered model on a dataset."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from adt.cli._common import (
    JsonOption,
    Workspace,
    emit_json,
    help_summary,
    load_sideslip_model,
    print_metrics,
    resolve_datasets,
    stderr,
)

if TYPE_CHECKING:
    from adt.sideslip import SideslipRuntime

_EXAMPLE = """
Example:

  adt validate --model production --data .adt/datasets/ds-9f8e7d --json
"""


def validate(
    model: Annotated[str, typer.Option(help="v3, 3 or an alias")],
    data: Annotated[list[str], typer.Option("--data", help="dataset folder or id (repeat)")],
    labels: Annotated[str | None, typer.Option(help="truth | ekf")] = None,
    out: Annotated[Path | None, typer.Option(help="folder for the plots")] = None,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    registry: Annotated[str | None, typer.Option(help="registry folder or http(s) URL")] = None,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no table")] = False,
    adapt: Annotated[bool, typer.Option(
        "--adapt", help="also score each row prequentially with the model adapted online"
    )] = False,
) -> None:
    """Alpha and lateral-velocity errors of a model on a dataset, beside alpha = 0."""
    from adt.gp_training import validate_model

    ws = Workspace.resolve(home, registry)
    datasets = resolve_datasets(data, ws.home)
    version_name, runtime = load_sideslip_model(ws, model)
    ids = [d.id for d in datasets]
    plot_dir = out or ws.home / "runs" / f"validate-{version_name}-{'+'.join(ids)}"
    trained_on = set(runtime.metadata.get("dataset_ids") or [])
    in_sample = sorted(trained_on & set(ids))
    if in_sample and not quiet:
        stderr.print(f"warning: {version_name} was trained on {', '.join(in_sample)}: these "
                     "figures are in-sample (adt train's own held-out figures are not)",
                     highlight=False, markup=False)
    result = validate_model(runtime, datasets, labels=labels, plot_dir=plot_dir,
                            plot_title=f"{version_name} on {', '.join(ids)}")
    metrics = result.headline()
    if adapt:
        metrics = {**metrics, **_prequential(runtime, datasets, labels)}
    if json_out:
        emit_json({"model": version_name, "datasets": ids, "in_sample": in_sample,
                   "labels": result.label_source, "rows": result.n_rows, **metrics,
                   "domain": runtime.metadata.get("domain"),
                   "zero_alpha": result.zero.model_dump(), "plots": result.plots})
        return
    if not quiet:
        print_metrics(f"{version_name} on {', '.join(d.id for d in datasets)}", metrics)


def _prequential(runtime: SideslipRuntime, datasets: list[Any], labels: str | None
                 ) -> dict[str, float | None]:
    """The adapted model's prequential metrics, keys prefixed ``adapted_``."""
    from adt.gp_training import gather, prequential_predictions, validation_from_predictions

    samples = gather(datasets, labels)
    pred, std, _ = prequential_predictions(runtime, samples)
    head = validation_from_predictions(samples, pred, std).headline()
    return {f"adapted_{k}": v for k, v in head.items() if not k.startswith("zero_")}


def register(app: typer.Typer) -> None:
    """Add ``adt validate``."""
    app.command(
        short_help=help_summary(validate.__doc__),
        help=(validate.__doc__ or "") + _EXAMPLE,
    )(validate)
