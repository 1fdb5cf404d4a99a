"""A campaign's projection as its configuration asks for it: the cavity's RF operating point and the rows of
``projection.csv`` for the configured candidates and margins (:func:`benchfit.projection.weights.project`)."""

from benchfit.fits.damper import exact_shape_parameters
from benchfit.projection import rf
from benchfit.projection.weights import Cavity, project


def cavity(cfg):
    """The cavity's RF operating point (f_r, V_acc, R/Q, Q0) for the power projection.

    Returns
    -------
    Cavity
    """
    c = cfg.settings["cavity"]
    return Cavity(f_r_hz=c["f_r_hz"], v_acc_v=c["v_acc_v"], r_over_q_ohm=c["r_over_q_ohm"], q0=rf.q0_of(c),
                  present_forward_power_w=c["present_forward_power_w"])


def project_campaign(cfg, dfit, const, cav, candidates=None, margins=None, two_d=True):
    """Projection rows for candidate weights and margins (default: the configuration's).

    Parameters
    ----------
    cfg : CampaignConfig
    dfit : DamperFit
    const : Constants
    cav : Cavity
    candidates, margins : list of float, optional
        Weights in grams and bandwidth margins; default the configuration's.
    two_d : bool
        Also the 2D (circular and elliptical drive) columns.

    Returns
    -------
    list of dict
        One row per (weight, margin), the columns of ``projection.csv``.
    """
    p = cfg.settings["projection"]
    shape = exact_shape_parameters(dfit.free, cfg.settings["constants"]["eps"]["value"]) if two_d else None
    rows = project(dfit, const, cav, candidates or p["candidates_g"], margins or p["margins"],
                   reference_g=p["reference_weight_g"], shape=shape)
    return rows
