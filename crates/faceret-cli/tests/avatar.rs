//! `faceret inspect` and `faceret tables --part` on the avatar fixtures
//! (tests/fixtures/make_avatar_fixtures.py): one entry per glTF mesh, the face picked by
//! default, parts chosen by mesh name, compressed files read like plain ones.

use serde_json::Value;

mod common;
use common::{faceret, failed, ok};

#[test]
fn inspect_lists_one_entry_per_mesh_and_the_default_face() {
    for file in ["avatar.glb", "avatar_quantized.glb", "avatar_anime.glb"] {
        let path = format!("tests/fixtures/{file}");
        let json: Value = serde_json::from_str(&ok(&faceret(&["inspect", &path, "--json"])))
            .expect("inspect --json prints JSON");
        let meshes = json["meshes"].as_array().unwrap();
        let names: Vec<&str> = meshes.iter().map(|m| m["name"].as_str().unwrap()).collect();
        assert_eq!(
            names,
            [
                "AvatarHair",
                "AvatarBody",
                "AvatarHead",
                "AvatarTeeth",
                "EyeLeft",
                "EyeRight"
            ],
            "{file}"
        );
        let head = &meshes[2];
        assert_eq!(head["vertices"], 333);
        assert_eq!(head["morph_targets"], 18);
        assert_eq!(head["target_names"][0], "jawOpen");
        assert_eq!(head["node"], "AvatarHead");
        assert!(head["skin"].as_u64().is_some());
        assert_eq!(head["transform"].as_array().unwrap().len(), 16);
        assert_eq!(json["default_mesh"], "AvatarHead");
        assert_eq!(json["vertices"], 609);
        assert!(json.get("geometry").is_none(), "--full only");
    }
    let text = ok(&faceret(&["inspect", "tests/fixtures/avatar.glb"]));
    assert!(
        text.contains("meshes:        6 (fit and landmarks use 'AvatarHead'"),
        "{text}"
    );
    let full = ok(&faceret(&[
        "inspect",
        "tests/fixtures/avatar.glb",
        "--json",
        "--full",
    ]));
    let json: Value = serde_json::from_str(&full).unwrap();
    assert_eq!(json["geometry"]["positions"].as_array().unwrap().len(), 609);
    assert_eq!(
        json["geometry"]["morph_targets"].as_array().unwrap().len(),
        18
    );
}

#[test]
fn tables_take_a_mesh_name_as_part() {
    let lm = "tests/fixtures/avatar_landmarks.json";
    let run = |file: &str, part: &str| {
        faceret(&[
            "tables",
            &format!("tests/fixtures/{file}"),
            "--landmarks",
            lm,
            "--part",
            part,
            "--json",
        ])
    };
    let json: Value = serde_json::from_str(&ok(&run("avatar.glb", "AvatarHead"))).unwrap();
    assert_eq!(json["vertices"], 333);
    assert_eq!(json["landmarks"].as_array().unwrap().len(), 88);
    // Landmarks are reported as vertices of the whole file; the face's come after the hair's
    // (50) and the body's (96).
    let first = json["landmarks"][0].as_u64().unwrap();
    assert!((146..146 + 333).contains(&first), "{first}");
    // The quantised file keeps the vertex order, so the same landmark file fits it.
    let q: Value = serde_json::from_str(&ok(&run("avatar_quantized.glb", "AvatarHead"))).unwrap();
    assert_eq!(q["landmarks"], json["landmarks"]);
    let m = failed(&run("avatar.glb", "EyeLeft"));
    assert!(m.contains("is not in the selected region"), "{m}");
    let m = failed(&run("avatar.glb", "Face"));
    assert!(
        m.contains("no mesh, node, part or material named") && m.contains("'AvatarHead'"),
        "{m}"
    );
}
