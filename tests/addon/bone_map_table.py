"""Prints how Detect Bone Map does on every rig it is tested on (issue 21), as a Markdown table
"rig | joints mapped / 21 | wrong or missing joints":

    .venv/bin/python tests/addon/bone_map_table.py [RIGS_DEV_DIR]

the rigs of rigs-dev (default ``/tmp/motionmae-data/rigs-dev``; left out when absent) imported with
Blender's own importers, Rigify's metarig, the rig it generates and a deform-only copy of that one, and
the name sets of ``tests/motion/test_bone_names.py``. The expected bones are those of the tests
(:data:`test_bone_map_blender.RIGS_DEV`, :data:`test_bone_names.CONVENTIONS`).
"""

from __future__ import annotations

import sys
from pathlib import Path

from motionmae_core.app.blender import use_a_throwaway_blender_configuration

REPO = Path(__file__).resolve().parents[2]


def _rows_in_blender(rigs_dev: Path) -> list[tuple[str, str, str]]:
    use_a_throwaway_blender_configuration()
    import bpy

    from blender_addon import bone_map
    from tests.addon import test_bone_map_blender as blender_tests
    from tests.motion.test_bone_names import mapping_table_row

    def row(name, armature, want):
        rig = bone_map.armature_rig(armature)
        return mapping_table_row(name, rig.names, rig.parents, want)

    rows = []
    for filename, want in blender_tests.RIGS_DEV.items():
        if (rigs_dev / filename).exists():
            bpy.ops.wm.read_factory_settings(use_empty=True)
            rows.append(row(filename, blender_tests.import_rig(bpy, rigs_dev / filename), want))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    metarig, rig = blender_tests.rigify_rigs(bpy)
    rows.append(row("Rigify human metarig (bpy)", metarig, blender_tests.RIGIFY_METARIG))
    rows.append(row("Rigify generated rig (bpy)", rig, blender_tests.RIGIFY_GENERATED))
    copy = blender_tests.deform_only_copy(bpy, rig)
    rows.append(row("Rigify generated, deform bones only (bpy)", copy, blender_tests.RIGIFY_DEFORM_ONLY))
    return rows


def main(rigs_dev: Path) -> None:
    sys.path[:0] = [str(REPO)]  # the tests package and the project
    from tests.motion.test_bone_names import CONVENTIONS, mapping_table_row

    rows = _rows_in_blender(rigs_dev)
    rows += [mapping_table_row(f"{name} (names)", *rig, want) for name, (rig, want) in CONVENTIONS.items()]
    print("| rig | joints mapped / 21 | wrong or missing joints |")
    print("|---|---|---|")
    for rig, mapped, problems in rows:
        print(f"| {rig} | {mapped} | {problems} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("/tmp/motionmae-data/rigs-dev"))
