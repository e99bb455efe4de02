//! Model bundles (docs/bundle.md): a folder with `faceret.json`, `model.onnx`, both rest meshes
//! and both landmark files. [`Bundle::load`] reads and checks everything the engine needs and
//! computes both characters' pooling tables, which the graph takes as inputs.

use std::path::{Component, Path, PathBuf};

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

/// The most characters of a manifest value an error message quotes.
const QUOTE_MAX: usize = 60;

/// A manifest's fields as docs/bundle.md defines them, checked from its text alone: what
/// [`Bundle::load`] knows before it opens any other file of the bundle.
#[derive(Debug, Clone)]
pub struct Manifest {
    /// The ONNX file's name inside the bundle folder.
    pub model: String,
    pub a: CharacterEntry,
    pub b: CharacterEntry,
    /// `checksums`: (file name, SHA-256 in lowercase hex) of each file listed; empty when the
    /// manifest has none (bundles exported before checksums were written).
    pub checksums: Vec<(String, String)>,
    /// The whole manifest as written (normalisation, training configuration, metrics, ...).
    pub value: serde_json::Value,
}

/// `characters.a` or `characters.b` of a manifest.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CharacterEntry {
    /// May be empty (absent from the manifest).
    pub name: String,
    /// The rest mesh's file name inside the bundle folder.
    pub rest: String,
    /// The landmark file's name inside the bundle folder.
    pub landmarks: String,
    pub vertices: u64,
}

impl Manifest {
    /// Parses and checks manifest text; `path` names it in errors. Refuses anything but a JSON
    /// object with the known `format` and `version`, a `landmark_count` other than 88 (when
    /// given), and file names that are not plain names inside the bundle folder (absolute,
    /// `..`, empty). `python/faceret_train/bundle/read.py` refuses exactly the same.
    pub fn parse(text: &str, path: &Path) -> Result<Manifest> {
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| Error::format(path, format!("not valid JSON: {e}")))?;
        let bad = |message: String| Error::format(path, message);
        let top = value.as_object().ok_or_else(|| {
            bad(format!(
                "not a faceret bundle manifest: the top level is {}, not an object",
                kind(&value)
            ))
        })?;
        match field(top, "format") {
            Some(serde_json::Value::String(f)) if f == BUNDLE_FORMAT => {}
            Some(serde_json::Value::String(f)) => {
                return Err(bad(format!(
                    "unknown format '{}' (expected '{BUNDLE_FORMAT}')",
                    f.escape_debug()
                )))
            }
            Some(other) => {
                return Err(bad(format!(
                    "unknown format {} (expected '{BUNDLE_FORMAT}')",
                    quote(other)
                )))
            }
            None => return Err(bad(format!("no 'format' (expected '{BUNDLE_FORMAT}')"))),
        }
        match field(top, "version").map(|v| (v.as_u64(), v)) {
            Some((Some(BUNDLE_VERSION), _)) => {}
            Some((Some(v), _)) => {
                return Err(bad(format!(
                    "bundle version {v} is not known to this faceret (it reads version \
                     {BUNDLE_VERSION})"
                )))
            }
            Some((None, v)) => {
                return Err(bad(format!(
                    "'version' must be a whole number, not {}",
                    quote(v)
                )))
            }
            None => return Err(bad("no 'version'".into())),
        }
        if let Some(v) = field(top, "landmark_count") {
            match v.as_u64() {
                Some(k) if k == LANDMARK_COUNT as u64 => {}
                Some(k) => {
                    return Err(bad(format!(
                        "landmark_count is {k}; faceret pools over {LANDMARK_COUNT} landmarks"
                    )))
                }
                None => {
                    return Err(bad(format!(
                        "'landmark_count' must be a whole number, not {}",
                        quote(v)
                    )))
                }
            }
        }
        let model =
            file_name_field(top, "model", "model", " (the ONNX file's name)").map_err(bad)?;
        let chars = match field(top, "characters") {
            Some(serde_json::Value::Object(c)) => c,
            Some(other) => {
                return Err(bad(format!(
                    "'characters' must be an object, not {}",
                    kind(other)
                )))
            }
            None => return Err(bad("no 'characters'".into())),
        };
        let a = character_entry(chars, Side::A).map_err(bad)?;
        let b = character_entry(chars, Side::B).map_err(bad)?;
        let checksums = checksums_field(top).map_err(bad)?;
        Ok(Manifest {
            model,
            a,
            b,
            checksums,
            value,
        })
    }

    pub fn character(&self, side: Side) -> &CharacterEntry {
        match side {
            Side::A => &self.a,
            Side::B => &self.b,
        }
    }
}

type Object = serde_json::Map<String, serde_json::Value>;

/// A field that is present and not `null`.
fn field<'a>(object: &'a Object, name: &str) -> Option<&'a serde_json::Value> {
    object.get(name).filter(|v| !v.is_null())
}

fn character_entry(chars: &Object, side: Side) -> std::result::Result<CharacterEntry, String> {
    let key = format!("characters.{}", side.key());
    let c = match field(chars, side.key()) {
        Some(serde_json::Value::Object(c)) => c,
        Some(other) => return Err(format!("'{key}' must be an object, not {}", kind(other))),
        None => return Err(format!("no '{key}'")),
    };
    let name = match c.get("name") {
        None => String::new(),
        Some(serde_json::Value::String(n)) => n.clone(),
        Some(other) => {
            return Err(format!(
                "'{key}.name' must be a string, not {}",
                kind(other)
            ))
        }
    };
    let rest = file_name_field(c, "rest", &format!("{key}.rest"), "")?;
    let landmarks = file_name_field(c, "landmarks", &format!("{key}.landmarks"), "")?;
    let vertices = match field(c, "vertices") {
        Some(v) => v
            .as_u64()
            .ok_or_else(|| format!("'{key}.vertices' must be a whole number, not {}", quote(v)))?,
        None => return Err(format!("no '{key}.vertices'")),
    };
    Ok(CharacterEntry {
        name,
        rest,
        landmarks,
        vertices,
    })
}

/// A string field naming a file inside the bundle folder.
fn file_name_field(
    object: &Object,
    name: &str,
    label: &str,
    what: &str,
) -> std::result::Result<String, String> {
    let value = match field(object, name) {
        Some(serde_json::Value::String(s)) => s,
        Some(other) => {
            return Err(format!(
                "'{label}' must be a file name (a string), not {}",
                kind(other)
            ))
        }
        None => return Err(format!("no '{label}'{what}")),
    };
    check_file_name(value, label)?;
    Ok(value.clone())
}

/// A plain name of a file inside the bundle folder (no absolute path, no `..`, no NUL).
fn check_file_name(value: &str, label: &str) -> std::result::Result<(), String> {
    let rel = Path::new(value);
    if value.is_empty()
        || value.contains('\0')
        || rel.is_absolute()
        || rel
            .components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(format!(
            "'{label}' = '{}' must be a file name inside the bundle folder",
            value.escape_debug()
        ));
    }
    Ok(())
}

/// The prefix of a checksum in the manifest.
const SHA256: &str = "sha256:";

/// `checksums` (optional): an object of file name → `"sha256:HEX"` (64 hex digits).
fn checksums_field(top: &Object) -> std::result::Result<Vec<(String, String)>, String> {
    let map = match field(top, "checksums") {
        None => return Ok(Vec::new()),
        Some(serde_json::Value::Object(map)) => map,
        Some(other) => {
            return Err(format!(
                "'checksums' must be an object of file name → \"sha256:HEX\", not {}",
                kind(other)
            ))
        }
    };
    let mut out = Vec::with_capacity(map.len());
    for (name, digest) in map {
        check_file_name(name, "checksums")?;
        let hex = digest
            .as_str()
            .and_then(|d| d.strip_prefix(SHA256))
            .filter(|h| h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()))
            .ok_or_else(|| {
                format!(
                    "'checksums.{}' must be \"sha256:\" and 64 hex digits, not {}",
                    name.escape_debug(),
                    quote(digest)
                )
            })?;
        out.push((name.clone(), hex.to_ascii_lowercase()));
    }
    Ok(out)
}

/// The SHA-256 of the file `path`, in lowercase hex.
pub fn sha256_of(path: &Path) -> Result<String> {
    use sha2::Digest;
    let bytes = crate::files::read_regular(path, crate::files::MAX_FILE_BYTES)?;
    let digest = sha2::Sha256::digest(&bytes);
    Ok(digest.iter().map(|b| format!("{b:02x}")).collect())
}

/// With `checksums` in the manifest: it lists every file the bundle reads (`members`), and
/// each listed file has its checksum. A bundle without `checksums` (exported before them)
/// loads unchecked.
fn verify_checksums(dir: &Path, manifest: &Manifest, manifest_path: &Path) -> Result<()> {
    if manifest.checksums.is_empty() {
        return Ok(());
    }
    let members = [
        &manifest.model,
        &manifest.a.rest,
        &manifest.a.landmarks,
        &manifest.b.rest,
        &manifest.b.landmarks,
    ];
    // `./a_rest.glb` and `a_rest.glb` name one file
    let plain = |name: &str| -> PathBuf {
        Path::new(name)
            .components()
            .filter(|c| !matches!(c, Component::CurDir))
            .collect()
    };
    let listed = |name: &str| {
        let key = plain(name);
        manifest.checksums.iter().find(|(n, _)| plain(n) == key)
    };
    for name in members {
        let Some((_, expected)) = listed(name) else {
            return Err(Error::format(
                manifest_path,
                format!("'checksums' lists no '{name}', a file of the bundle"),
            ));
        };
        let path = dir.join(name);
        let got = sha256_of(&path)?;
        if got != *expected {
            return Err(Error::format(
                &path,
                format!(
                    "its SHA-256 is {got}, but {} says {SHA256}{expected}: the file changed \
                     or was damaged after export",
                    manifest_path.display()
                ),
            ));
        }
    }
    Ok(())
}

/// What kind of JSON value this is, for messages.
fn kind(value: &serde_json::Value) -> &'static str {
    match value {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "a list",
        serde_json::Value::Object(_) => "an object",
    }
}

/// A value as JSON text, cut to [`QUOTE_MAX`] characters.
fn quote(value: &serde_json::Value) -> String {
    let text = value.to_string();
    if text.chars().count() <= QUOTE_MAX {
        text
    } else {
        let cut: String = text.chars().take(QUOTE_MAX).collect();
        format!("{cut}...")
    }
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
        let read = crate::files::read_regular_text(&manifest_path, crate::files::MAX_JSON_BYTES);
        let text = read.map_err(|e| match e {
            Error::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound => {
                Error::format(
                    &manifest_path,
                    "missing: this folder is not a faceret model bundle (no faceret.json)",
                )
            }
            other => other,
        })?;
        let manifest = Manifest::parse(&text, &manifest_path)?;
        let model_path = member(dir, &manifest_path, "model", &manifest.model)?;
        let a = load_character(dir, &manifest_path, Side::A, &manifest.a)?;
        let b = load_character(dir, &manifest_path, Side::B, &manifest.b)?;
        verify_checksums(dir, &manifest, &manifest_path)?;
        Ok(Bundle {
            dir: dir.to_path_buf(),
            manifest: manifest.value,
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

/// A file named by the manifest (its name checked by [`Manifest::parse`]) that exists.
fn member(dir: &Path, manifest: &Path, field: &str, name: &str) -> Result<PathBuf> {
    let path = dir.join(name);
    match std::fs::metadata(&path) {
        Ok(meta) if meta.is_file() => Ok(path),
        // a symlink to /dev/zero or a FIFO is there, but is not a file to read
        Ok(meta) => Err(crate::files::not_regular(&path, &meta)),
        Err(_) => Err(Error::format(
            &path,
            format!("missing: {} names it as '{field}'", manifest.display()),
        )),
    }
}

fn load_character(
    dir: &Path,
    manifest: &Path,
    side: Side,
    raw: &CharacterEntry,
) -> Result<Character> {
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
        return Err(Error::vertex_count(
            context,
            "the rest mesh",
            rest.vertex_count(),
            format!(
                "characters.{key}.vertices of {} (character {key})",
                manifest.display()
            ),
            usize::try_from(raw.vertices).unwrap_or(usize::MAX),
        ));
    }
    let landmarks = LandmarkFile::load(&landmarks_path)?
        .landmarks88(&rest.positions, &landmarks_path.display().to_string())?;
    let tables =
        PoolingTables::compute(&rest.positions, &rest.edges(), &landmarks).map_err(|e| {
            e.in_context(format!(
                "{} with {}",
                rest_path.display(),
                landmarks_path.display()
            ))
        })?;
    Ok(Character {
        name: raw.name.clone(),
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
