//! Model bundles (docs/bundle.md): a folder with `faceret.json`, `model.onnx`, both rest meshes
//! and both landmark files. [`Bundle::load`] reads and checks everything the engine needs and
//! computes both characters' pooling tables, which the graph takes as inputs.

use std::path::{Component, Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::landmarks::{LandmarkFile, LANDMARK_COUNT};
use crate::mesh::Mesh;
use crate::tables::PoolingTables;

/// The `format` a manifest must carry.
pub const BUNDLE_FORMAT: &str = "faceret-bundle";
/// The manifest version this faceret reads.
pub const BUNDLE_VERSION: u64 = 1;
/// The manifest's file name inside a bundle folder.
pub const MANIFEST: &str = "faceret.json";

#[derive(Debug, Deserialize)]
struct RawManifest {
    format: Option<String>,
    version: Option<u64>,
    model: Option<String>,
    landmark_count: Option<u64>,
    characters: Option<RawCharacters>,
}

#[derive(Debug, Deserialize)]
struct RawCharacters {
    a: Option<RawCharacter>,
    b: Option<RawCharacter>,
}

#[derive(Debug, Deserialize)]
struct RawCharacter {
    #[serde(default)]
    name: String,
    rest: String,
    landmarks: String,
    vertices: u64,
}

/// Which character of a bundle: `a` (the source of `b_from_a`) or `b`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    A,
    B,
}

impl Side {
    /// The prefix of this character's graph inputs: `a` or `b`.
    pub fn key(self) -> &'static str {
        match self {
            Side::A => "a",
            Side::B => "b",
        }
    }

    pub fn other(self) -> Side {
        match self {
            Side::A => Side::B,
            Side::B => Side::A,
        }
    }
}

/// One character of a bundle, ready for the graph.
#[derive(Debug, Clone)]
pub struct Character {
    /// `characters.*.name` of the manifest (may be empty).
    pub name: String,
    pub rest_path: PathBuf,
    pub landmarks_path: PathBuf,
    /// The rest mesh, as read from the GLB (its morph targets too, when it has any).
    pub rest: Mesh,
    /// All 88 landmark vertex indices.
    pub landmarks: Vec<u32>,
    /// The pooling and neighbourhood tables the graph is fed.
    pub tables: PoolingTables,
}

impl Character {
    pub fn vertex_count(&self) -> usize {
        self.rest.vertex_count()
    }
}

/// A checked bundle: manifest, the model's path, both characters with their tables.
#[derive(Debug, Clone)]
pub struct Bundle {
    pub dir: PathBuf,
    /// The whole manifest as written (normalisation, training configuration, metrics, ...).
    pub manifest: serde_json::Value,
    pub model_path: PathBuf,
    pub a: Character,
    pub b: Character,
}

impl Bundle {
    /// Reads `dir/faceret.json` and everything it names. Refuses (with an error naming the
    /// file) a bundle whose format or version it does not know, whose files are missing or
    /// outside the folder, whose rest meshes' vertex counts differ from the manifest, or whose
    /// landmark files do not give 88 distinct vertices of their mesh.
    pub fn load(dir: &Path) -> Result<Bundle> {
        let manifest_path = dir.join(MANIFEST);
        if !dir.is_dir() {
            return Err(Error::format(
                dir,
                "no such model bundle folder (a bundle is a folder with faceret.json, \
                 model.onnx, a_rest.glb, b_rest.glb and two landmark files)",
            ));
        }
        let text = std::fs::read_to_string(&manifest_path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                Error::format(
                    &manifest_path,
                    "missing: this folder is not a faceret model bundle (no faceret.json)",
                )
            } else {
                Error::io(&manifest_path, e)
            }
        })?;
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| Error::format(&manifest_path, format!("not valid JSON: {e}")))?;
        let raw: RawManifest = serde_json::from_value(value.clone()).map_err(|e| {
            Error::format(
                &manifest_path,
                format!("not a faceret bundle manifest: {e}"),
            )
        })?;
        let bad = |message: String| Error::format(&manifest_path, message);
        match raw.format.as_deref() {
            Some(BUNDLE_FORMAT) => {}
            Some(other) => {
                return Err(bad(format!(
                    "unknown format '{other}' (expected '{BUNDLE_FORMAT}')"
                )))
            }
            None => return Err(bad(format!("no 'format' (expected '{BUNDLE_FORMAT}')"))),
        }
        match raw.version {
            Some(BUNDLE_VERSION) => {}
            Some(v) => {
                return Err(bad(format!(
                    "bundle version {v} is not known to this faceret (it reads version \
                     {BUNDLE_VERSION})"
                )))
            }
            None => return Err(bad("no 'version'".into())),
        }
        if let Some(k) = raw.landmark_count {
            if k != LANDMARK_COUNT as u64 {
                return Err(bad(format!(
                    "landmark_count is {k}; faceret pools over {LANDMARK_COUNT} landmarks"
                )));
            }
        }
        let model = raw
            .model
            .ok_or_else(|| bad("no 'model' (the ONNX file's name)".into()))?;
        let model_path = member(dir, &manifest_path, "model", &model)?;
        let chars = raw
            .characters
            .ok_or_else(|| bad("no 'characters'".into()))?;
        let a = chars
            .a
            .ok_or_else(|| bad("no 'characters.a'".into()))
            .and_then(|c| load_character(dir, &manifest_path, Side::A, c))?;
        let b = chars
            .b
            .ok_or_else(|| bad("no 'characters.b'".into()))
            .and_then(|c| load_character(dir, &manifest_path, Side::B, c))?;
        Ok(Bundle {
            dir: dir.to_path_buf(),
            manifest: value,
            model_path,
            a,
            b,
        })
    }

    pub fn character(&self, side: Side) -> &Character {
        match side {
            Side::A => &self.a,
            Side::B => &self.b,
        }
    }
}

/// A file named by the manifest: a relative path inside the bundle folder that exists.
fn member(dir: &Path, manifest: &Path, field: &str, name: &str) -> Result<PathBuf> {
    let rel = Path::new(name);
    if name.is_empty()
        || rel.is_absolute()
        || rel
            .components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(Error::format(
            manifest,
            format!("'{field}' = '{name}' must be a file name inside the bundle folder"),
        ));
    }
    let path = dir.join(rel);
    if !path.is_file() {
        return Err(Error::format(
            &path,
            format!("missing: {} names it as '{field}'", manifest.display()),
        ));
    }
    Ok(path)
}

fn load_character(dir: &Path, manifest: &Path, side: Side, raw: RawCharacter) -> Result<Character> {
    let key = side.key();
    let rest_path = member(dir, manifest, &format!("characters.{key}.rest"), &raw.rest)?;
    let landmarks_path = member(
        dir,
        manifest,
        &format!("characters.{key}.landmarks"),
        &raw.landmarks,
    )?;
    let rest = crate::io::load_mesh(&rest_path)?;
    let context = rest_path.display().to_string();
    rest.validate(&context)?;
    if rest.vertex_count() as u64 != raw.vertices {
        return Err(Error::invalid(
            context,
            format!(
                "the rest mesh has {} vertices but {} says characters.{key}.vertices = {}",
                rest.vertex_count(),
                manifest.display(),
                raw.vertices
            ),
        ));
    }
    let landmarks = LandmarkFile::load(&landmarks_path)?
        .landmarks88(&rest.positions, &landmarks_path.display().to_string())?;
    let tables = PoolingTables::compute(&rest.positions, &rest.edges(), &landmarks).map_err(
        |e| match e {
            Error::Invalid { message, .. } => Error::invalid(
                format!("{} with {}", rest_path.display(), landmarks_path.display()),
                message,
            ),
            other => other,
        },
    )?;
    Ok(Character {
        name: raw.name,
        rest_path,
        landmarks_path,
        rest,
        landmarks,
        tables,
    })
}

/// The six table inputs of one character, in the graph's dtypes (docs/bundle.md).
#[derive(Debug, Clone)]
pub struct TableFeeds {
    pub side: Side,
    pub vertex_count: usize,
    pub mesh_width: usize,
    pub pooled_count: usize,
    pub pooled_width: usize,
    pub mesh_nbr_idx: Vec<i64>,
    pub mesh_nbr_w: Vec<f32>,
    pub assign: Vec<i64>,
    pub pool_w: Vec<f32>,
    pub pooled_nbr_idx: Vec<i64>,
    pub pooled_nbr_w: Vec<f32>,
}

impl TableFeeds {
    pub fn new(side: Side, tables: &PoolingTables) -> TableFeeds {
        let widen = |v: &[u32]| v.iter().map(|&x| i64::from(x)).collect::<Vec<i64>>();
        TableFeeds {
            side,
            vertex_count: tables.assignment.len(),
            mesh_width: tables.mesh_neighbors.width,
            pooled_count: tables.pooled_neighbors.node_count(),
            pooled_width: tables.pooled_neighbors.width,
            mesh_nbr_idx: widen(&tables.mesh_neighbors.indices),
            mesh_nbr_w: tables.mesh_neighbors.weights.clone(),
            assign: widen(&tables.assignment),
            pool_w: tables.pool_weights.clone(),
            pooled_nbr_idx: widen(&tables.pooled_neighbors.indices),
            pooled_nbr_w: tables.pooled_neighbors.weights.clone(),
        }
    }

    /// `(input name, shape, data)` of the integer tables.
    pub fn int_inputs(&self) -> [(String, Vec<usize>, &[i64]); 3] {
        let k = self.side.key();
        [
            (
                format!("{k}_mesh_nbr_idx"),
                vec![self.vertex_count, self.mesh_width],
                &self.mesh_nbr_idx,
            ),
            (format!("{k}_assign"), vec![self.vertex_count], &self.assign),
            (
                format!("{k}_pooled_nbr_idx"),
                vec![self.pooled_count, self.pooled_width],
                &self.pooled_nbr_idx,
            ),
        ]
    }

    /// `(input name, shape, data)` of the float tables.
    pub fn float_inputs(&self) -> [(String, Vec<usize>, &[f32]); 3] {
        let k = self.side.key();
        [
            (
                format!("{k}_mesh_nbr_w"),
                vec![self.vertex_count, self.mesh_width],
                &self.mesh_nbr_w,
            ),
            (format!("{k}_pool_w"), vec![self.vertex_count], &self.pool_w),
            (
                format!("{k}_pooled_nbr_w"),
                vec![self.pooled_count, self.pooled_width],
                &self.pooled_nbr_w,
            ),
        ]
    }
}

/// Every graph input name docs/bundle.md defines, in its order.
pub fn input_names() -> Vec<String> {
    let mut names = vec!["a_vertices".to_string(), "b_vertices".to_string()];
    for k in ["a", "b"] {
        for t in [
            "mesh_nbr_idx",
            "mesh_nbr_w",
            "assign",
            "pool_w",
            "pooled_nbr_idx",
            "pooled_nbr_w",
        ] {
            names.push(format!("{k}_{t}"));
        }
    }
    names
}
