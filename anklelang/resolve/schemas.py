"""Which attributes each block kind accepts (and how they are read), which repeat, which are required."""
from __future__ import annotations

from anklelang import units as U
from anklelang.resolve.anatomy_readers import (_bone_exclude, _bone_frame, _bone_ground, _bone_landmark, _bone_mesh,
                                               _bone_offset, _cart_bone, _cart_facing, _cart_material,
                                               _cart_thickness, _contact_between, _contact_bony, _contact_friction,
                                               _defaults_material, _iom_df, _iom_dt, _iom_fibula, _iom_prox,
                                               _iom_skew, _iom_spacing, _iom_tibia, _lig_fibers, _lig_group,
                                               _lig_insertion, _lig_origin, _lig_source, _lig_stiff, _lig_toe,
                                               _mat_kind, _mat_source, _mat_strain, _mat_stress, _model_side,
                                               _model_title, _model_units, _site_along, _site_along2, _site_at,
                                               _site_bone)
from anklelang.resolve.decls import (BoneDecl, CartilageDecl, ContactDecl, DataDecl, IomDecl, LigamentDecl,
                                     MaterialDecl, ProtocolDecl, RateDecl, SiteDecl, StudyDecl)
from anklelang.resolve.protocol_readers import (_data_case, _data_file, _data_marker, _dof_op, _phase_duration,
                                                _phase_hold, _phase_load, _phase_rotate, _phase_steps,
                                                _protocol_driven, _rate_reference, _rate_source, _rate_stiffening,
                                                _study_data, _study_kind, _study_protocols, _study_responses,
                                                _study_vary)
from anklelang.resolve.readers import Reader, _q, _set

SCHEMAS: dict[str, dict[str, Reader]] = {
    "model": {"title": _model_title, "side": _model_side, "units": _model_units},
    "defaults": {
        "fiber_stiffness": _set("fiber_stiffness", _q(U.STIFFNESS, "fiber_stiffness"), "stiffness"),
        "fiber_toe": _set("fiber_toe", _q(U.LENGTH, "fiber_toe", True)),
        "cartilage_material": _defaults_material,
        "friction": _set("friction", _q(U.DIMENSIONLESS, "friction", True), "friction"),
        "bone_density": _set("bone_density", _q(U.DENSITY, "bone density")),
        "site_tolerance": _set("site_tolerance", _q(U.LENGTH, "site_tolerance")),
        "bony_stiffness": _set("bony_stiffness", _q(U.PENALTY, "bony_stiffness")),
    },
    "material": {"kind": _mat_kind, "source": _mat_source, "strain": _mat_strain, "stress": _mat_stress,
                 "density": _set("density", _q(U.DENSITY, "density"))},
    "bone": {"mesh": _bone_mesh, "density": _set("density", _q(U.DENSITY, "density")),
             "frame": _bone_frame, "landmark": _bone_landmark, "exclude_above": _bone_exclude,
             "ground": _bone_ground, "offset": _bone_offset},
    "site": {"bone": _site_bone, "at": _site_at, "width": _set("width", _q(U.LENGTH, "width", True)),
             "along": _site_along, "width2": _set("width2", _q(U.LENGTH, "width2", True)),
             "along2": _site_along2, "tolerance": _set("tolerance", _q(U.LENGTH, "tolerance"))},
    "ligament": {"group": _lig_group, "origin": _lig_origin, "insertion": _lig_insertion,
                 "fibers": _lig_fibers, "toe": _lig_toe, "stiffness": _lig_stiff, "source": _lig_source},
    "iom": {"tibia": _iom_tibia, "fibula": _iom_fibula, "distal_tibia": _iom_dt, "distal_fibula": _iom_df,
            "proximal": _iom_prox, "fibers": _lig_fibers, "skewness": _iom_skew,
            "first_spacing": _iom_spacing, "toe": _lig_toe, "stiffness": _lig_stiff},
    "cartilage": {"bone": _cart_bone, "facing": _cart_facing,
                  "within": _set("within", _q(U.LENGTH, "within")), "thickness": _cart_thickness,
                  "max_thickness": _set("max_thickness", _q(U.LENGTH, "max_thickness")),
                  "material": _cart_material, "residual": _set("residual", _q(U.LENGTH, "residual", True))},
    "contact": {"between": _contact_between, "friction": _contact_friction, "bony_stiffness": _contact_bony},
    "protocol": {"driven": _protocol_driven},
    "phase": {"fix": _dof_op("fixed", False), "free": _dof_op("free", False),
              "prescribe": _dof_op("prescribed", True), "load": _phase_load, "rotate": _phase_rotate,
              "duration": _phase_duration, "hold": _phase_hold, "steps": _phase_steps},
    "data": {"file": _data_file, "case": _data_case, "marker_offset": _data_marker},
    "rate_dependence": {"reference_rate": _rate_reference, "stiffening": _rate_stiffening,
                        "source": _rate_source},
    "study": {"kind": _study_kind, "protocol": _study_protocols, "protocols": _study_protocols,
              "data": _study_data, "vary": _study_vary, "responses": _study_responses},
}
REPEATABLE = {("bone", "landmark"), ("phase", "fix"), ("phase", "free"), ("phase", "prescribe"),
              ("phase", "load"), ("data", "case"), ("data", "marker_offset"), ("study", "vary"), ("study", "responses"),
              ("model", "units")}
REQUIRED = {
    "bone": ("mesh",), "site": ("bone", "at"), "ligament": ("origin", "insertion"),
    "iom": ("tibia", "fibula", "distal_tibia", "distal_fibula", "proximal"),
    "cartilage": ("bone", "facing"), "contact": ("between",), "data": ("file",), "study": ("kind",),
    "material": ("strain", "stress"), "rate_dependence": ("reference_rate", "stiffening"),
}
NAMED = {"material": MaterialDecl, "bone": BoneDecl, "site": SiteDecl, "ligament": LigamentDecl,
         "iom": IomDecl, "cartilage": CartilageDecl, "contact": ContactDecl, "protocol": ProtocolDecl,
         "data": DataDecl, "study": StudyDecl, "rate_dependence": RateDecl}
_TABLE = {"material": "materials", "bone": "bones", "site": "sites", "ligament": "ligaments", "iom": "ioms",
          "cartilage": "cartilage", "contact": "contacts", "protocol": "protocols", "data": "datasets",
          "study": "studies", "rate_dependence": "rate_dependence"}
TOP_KINDS = ("model", "defaults", "include", "remove", "override") + tuple(NAMED)
