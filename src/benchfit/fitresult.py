"""The result of every fit in benchfit: plain data that round-trips to JSON.

Reports and plots are views of a :class:`FitResult`, never of live fitting state.
"""

import json
import math
from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class Parameter:
    """A fitted (or fixed) parameter: value, standard error, and whether it was fixed."""

    value: float
    stderr: float | None = None
    fixed: bool = False
    note: str = ""

    def to_dict(self):
        return {"value": _num(self.value), "stderr": _num(self.stderr), "fixed": self.fixed,
                **({"note": self.note} if self.note else {})}


@dataclass
class FitResult:
    """Values, standard errors, correlations, reduced chi-square, residuals, points used."""

    name: str
    model: str
    params: dict  # name -> Parameter
    success: bool
    message: str = ""
    redchi: float | None = None
    chisqr: float | None = None
    ndata: int = 0
    nvarys: int = 0
    correlations: dict = field(default_factory=dict)  # "a|b" -> coefficient
    residuals: list = field(default_factory=list)
    n_used: int = 0
    excluded: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    def __getitem__(self, key):
        return self.params[key]

    def value(self, key):
        return self.params[key].value

    def stderr(self, key):
        return self.params[key].stderr

    def to_dict(self):
        d = asdict(self)
        d["params"] = {k: p.to_dict() for k, p in self.params.items()}
        d["redchi"] = _num(self.redchi)
        d["chisqr"] = _num(self.chisqr)
        d["residuals"] = [_num(r) for r in self.residuals]
        return d

    def to_json(self, **kw):
        return json.dumps(self.to_dict(), allow_nan=False, **kw)

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        d["params"] = {k: Parameter(**p) for k, p in d["params"].items()}
        return cls(**d)

    @classmethod
    def from_json(cls, text):
        return cls.from_dict(json.loads(text))

    @property
    def plain_params(self):
        """Name -> {"value", "stderr", "fixed"}: plain numbers, for notebooks and JSON."""
        return {k: {"value": p.value, "stderr": p.stderr, "fixed": p.fixed} for k, p in self.params.items()}

    def fit_report(self, min_correl=0.1, names=None):
        """An lmfit-style text report: model, statistics, variables with errors, correlations, warnings.

        ``names`` renames parameters in the report (internal name -> shown name).
        """
        names = names or {}
        lines = ["[[Model]]", f"    {self.model}", "[[Fit Statistics]]",
                 f"    # data points      = {self.n_used}", f"    # variables        = {self.nvarys}"]
        if self.chisqr is not None:
            lines.append(f"    chi-square         = {self.chisqr:.5g}")
        if self.redchi is not None:
            lines.append(f"    reduced chi-square = {self.redchi:.5g}")
        lines.append(f"    converged          = {'yes' if self.success else 'NO'}")
        lines.append("[[Variables]]")
        width = max((len(names.get(k, k)) for k in self.params), default=0) + 1
        for k, p in self.params.items():
            name = f"{names.get(k, k)}:".ljust(width + 1)
            if p.fixed:
                lines.append(f"    {name} {p.value:.6g} (fixed{': ' + p.note if p.note else ''})")
            elif p.stderr is None:
                lines.append(f"    {name} {p.value:.6g} +/- ? (not determined)")
            else:
                rel = f" ({100 * abs(p.stderr / p.value):.2f}%)" if p.value else ""
                lines.append(f"    {name} {p.value:.6g} +/- {p.stderr:.4g}{rel}"
                             + (f" ({p.note})" if p.note else ""))
        corr = sorted(((abs(c), k, c) for k, c in self.correlations.items() if abs(c) >= min_correl), reverse=True)
        if corr:
            lines.append(f"[[Correlations]] (unreported correlations are < {min_correl:.3f})")
            for _, k, c in corr:
                a, b = k.split("|")
                lines.append(f"    C({names.get(a, a)}, {names.get(b, b)}) = {c:+.4f}")
        if self.warnings:
            lines.append("[[Warnings]]")
            lines += [f"    {w}" for w in self.warnings]
        return "\n".join(lines)

    def summary(self):
        """A short text summary, one parameter a line."""
        head = f"{self.name} ({self.model}): " + ("converged" if self.success else "DID NOT CONVERGE")
        lines = [head]
        if self.message and not self.success:
            lines.append(f"  {self.message}")
        for k, p in self.params.items():
            if p.fixed:
                err = f"(fixed{': ' + p.note if p.note else ''})"
            elif p.stderr is None:
                err = "+/- ? (no uncertainty estimate)"
            else:
                err = f"+/- {p.stderr:.3g}"
            lines.append(f"  {k:<18s} = {p.value:.6g} {err}")
        if self.redchi is not None:
            lines.append(f"  points used {self.n_used}, excluded {len(self.excluded)}, "
                         f"reduced chi-square {self.redchi:.3g}")
        for w in self.warnings:
            lines.append(f"  WARNING: {w}")
        return "\n".join(lines)


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def from_lmfit(name, model, result, *, excluded=(), notes=None, residuals=None):
    """Build a :class:`FitResult` from an lmfit MinimizerResult / ModelResult."""
    notes = notes or {}
    params = {}
    for k, p in result.params.items():
        if p.expr is not None:
            continue
        params[k] = Parameter(value=float(p.value), stderr=_num(p.stderr) if p.vary else None,
                              fixed=not p.vary, note=notes.get(k, ""))
    corr = {}
    for k, p in result.params.items():
        for other, c in (p.correl or {}).items():
            if k < other:
                corr[f"{k}|{other}"] = float(c)
    success = bool(result.success) and (result.errorbars or result.nvarys == 0)
    message = str(getattr(result, "message", ""))
    warnings = []
    if result.success and not result.errorbars and result.nvarys:
        warnings.append("uncertainties could not be estimated (singular covariance)")
    for k, p in result.params.items():
        if p.vary and p.expr is None and (math.isclose(p.value, p.min) or math.isclose(p.value, p.max)):
            warnings.append(f"parameter {k} is at its bound ({p.value:g})")
    res = residuals if residuals is not None else getattr(result, "residual", [])
    return FitResult(
        name=name, model=model, params=params, success=success, message=message,
        redchi=_num(result.redchi), chisqr=_num(result.chisqr), ndata=int(result.ndata),
        nvarys=int(result.nvarys), correlations=corr, residuals=[float(r) for r in res],
        n_used=int(result.ndata), excluded=list(excluded), warnings=warnings,
    )
