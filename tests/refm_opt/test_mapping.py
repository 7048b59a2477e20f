import pytest

from refm_opt.errors import InputError
from refm_opt.io.bvh import read_bvh
from refm_opt.mapping.name_tables import normalise_name
from refm_opt.mapping.rig_mapping import map_rig


def test_normalise_name_prefixes():
    assert normalise_name("mixamorig:LeftArm") == "leftarm"
    assert normalise_name("mixamorig12:LeftArm") == "leftarm"
    assert normalise_name("Armature|mixamorig_LeftArm") == "leftarm"
    assert normalise_name("CC_Base_L_Thigh") == "lthigh"
    assert normalise_name("upperarm01.L") == "upperarm01l"


def test_cc_base_rig(demo_clip):
    m = map_rig(demo_clip.skeleton)
    assert m.scheme == "cc_base"
    assert m.mapped["Hips"] == "CC_Base_Pelvis" and m.mapped["LeftArm"] == "CC_Base_L_Upperarm"
    assert "HeadTop_End" in m.missing and "CC_Base_L_Breast" in m.extra


def test_cmu_collar_rig(cmu131_path):
    m = map_rig(read_bvh(cmu131_path).skeleton)
    assert m.scheme == "cmu_collar"
    assert m.mapped["LeftArm"] == "LeftShoulder" and m.mapped["LeftShoulder"] == "LeftCollar"
    assert m.mapped["HeadTop_End"] == "Head_End"  # taken from the End Site
    assert "LeftHandIndex1" in m.missing


@pytest.mark.parametrize("prefix", ["", "mixamorig:", "mixamorig1:", "mixamorig7_"])
def test_mixamo_prefixes(demo_target, prefix):
    sk = demo_target.skeleton
    renamed = sk.with_names(tuple(prefix + n.split(":", 1)[1] for n in sk.names))
    m = map_rig(renamed)
    assert m.scheme == "mixamo" and len(m.mapped) == 65 and not m.extra


def test_user_mapping_file(tmp_path, demo_target):
    sk = demo_target.skeleton
    odd = sk.with_names(tuple(f"jnt_{k:02d}" for k in range(sk.num_joints)))
    with pytest.raises(InputError, match="cannot map"):
        map_rig(odd)
    lines = ["[joints]"] + [f'{n.split(":", 1)[1]} = "jnt_{k:02d}"' for k, n in enumerate(sk.names)]
    f = tmp_path / "map.toml"
    f.write_text("\n".join(lines))
    m = map_rig(odd, f)
    assert len(m.mapped) == 65 and m.mapped["LeftHand"] == f"jnt_{sk.index['mixamorig:LeftHand']:02d}"


def test_mapping_file_with_a_byte_order_mark(tmp_path, demo_target):
    f = tmp_path / "map.toml"
    f.write_bytes(b"\xef\xbb\xbf" + b'[joints]\nLeftHand = "mixamorig:LeftHand"\n')  # as Windows Notepad saves it
    assert map_rig(demo_target.skeleton, f).mapped["LeftHand"] == "mixamorig:LeftHand"


@pytest.mark.parametrize("text,message", [
    ('[joints]\nLeftElbow = "a"', "not a canonical joint"),
    ('[joints]\nLeftHand = "no_such_joint"', "no joint named"),
    ("[joints\n", "malformed TOML"),
    ('scheme = "blender"', "unknown scheme"),
])
def test_bad_mapping_file(tmp_path, demo_target, text, message):
    f = tmp_path / "map.toml"
    f.write_text(text)
    with pytest.raises(InputError, match=message) as err:
        map_rig(demo_target.skeleton, f)
    assert str(f) in str(err.value)


def test_unknown_joints_are_reported(demo_clip):
    sk = demo_clip.skeleton
    random_names = sk.with_names(tuple(f"bone{k}" for k in range(sk.num_joints)))
    with pytest.raises(InputError) as err:
        map_rig(random_names, source="rig.bvh")
    assert "rig.bvh" in str(err.value) and "LeftUpLeg" in str(err.value)


def test_shared_quaternius_unreal_scheme(shared_data):
    from refm_opt.io.gltf_read import read_gltf_character

    ch = read_gltf_character(shared_data / "characters" / "quaternius" / "Superhero_Male_FullBody.gltf")
    m = map_rig(ch.skeleton)
    assert m.scheme == "unreal" and m.missing == ["HeadTop_End"] and m.extra == ["root"]
