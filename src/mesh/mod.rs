#![warn(missing_docs)]
//! Triangle meshes: OBJ loading (via `tobj`) with typed, line-numbered errors, and test shapes.
//!
//! Positions are kept in f64 in the mesh's own (world) units. Triangles are counter-clockwise seen
//! from outside, i.e. their right-hand normal points out of the enclosed volume.

pub mod polygon;
mod sweep;
mod sweep_status;
pub mod shapes;

use glam::DVec3;
use rustc_hash::FxHashMap;
use std::path::{Path, PathBuf};

/// Errors raised while loading a mesh file; each names the file and, where it applies, the line.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The file holds nothing but blank lines and comments.
    #[error("{path}: empty OBJ file (no vertices, no faces)")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file has no polygon with three or more corners (points or lines only).
    #[error("{path}: no faces ({vertices} vertices, {points} point and {lines} line elements)")]
    NoFaces {
        /// The file.
        path: PathBuf,
        /// Number of `v` lines.
        vertices: usize,
        /// Number of point elements (`p` lines and one-corner `f` lines).
        points: usize,
        /// Number of line elements (`l` lines and two-corner `f` lines).
        lines: usize,
    },
    /// A line that cannot be parsed.
    #[error("{path}:{line}: malformed line: {message}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A vertex coordinate that is NaN or infinite.
    #[error("{path}:{line}: non-finite vertex coordinate")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{path}:{line}: vertex index {index} out of range (1..={vertex_count})")]
    IndexOutOfRange {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The index as written in the file (1-based, or negative = relative).
        index: i64,
        /// Number of vertices the index may refer to.
        vertex_count: usize,
    },
    /// No object or group of the requested name.
    #[error("{path}: no object or group named {name:?} (available: {available:?})")]
    NoSuchObject {
        /// The file.
        path: PathBuf,
        /// The requested name.
        name: String,
        /// Names present in the file.
        available: Vec<String>,
    },
    /// Every face of the selection has zero area.
    #[error("{path}: all {dropped} faces are degenerate (zero area)")]
    AllDegenerate {
        /// The file.
        path: PathBuf,
        /// Number of degenerate triangles dropped.
        dropped: usize,
    },
    /// A polygon whose outline cannot be triangulated (crossing itself, visiting a point twice,
    /// enclosing no area).
    #[error("{path}:{at}: {problem}")]
    BadPolygon {
        /// The file.
        path: PathBuf,
        /// The face's 1-based line number (or its number among the faces, when unknown).
        at: String,
        /// What is wrong with it (part of the message, so not a separate error source).
        problem: polygon::PolygonError,
    },
    /// An error reported by the OBJ parser that the line scan did not catch.
    #[error("{path}: OBJ parse error: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
}

/// An indexed triangle mesh in world units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions (world units).
    pub positions: Vec<DVec3>,
    /// Triangles as indices into `positions`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Mesh from positions (world units) and triangles (indices into `positions`).
    pub fn new(positions: Vec<DVec3>, triangles: Vec<[u32; 3]>) -> Self {
        TriMesh {
            positions,
            triangles,
        }
    }
    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }
    /// Number of triangles.
    pub fn face_count(&self) -> usize {
        self.triangles.len()
    }
    /// Corner positions of triangle `t` (world units).
    #[inline]
    pub fn triangle(&self, t: usize) -> [DVec3; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }
    /// World-space bounding box (min, max) of the vertices used by triangles; `None` without triangles.
    pub fn bounds(&self) -> Option<(DVec3, DVec3)> {
        let mut it = self
            .triangles
            .iter()
            .flatten()
            .map(|&i| self.positions[i as usize]);
        let first = it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p))))
    }
    /// Append another mesh (its indices are offset).
    pub fn append(&mut self, other: &TriMesh) {
        let off = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + off, t[1] + off, t[2] + off]),
        );
    }
    /// The same surface with reversed orientation (normals pointing the other way).
    pub fn flipped(&self) -> TriMesh {
        TriMesh {
            positions: self.positions.clone(),
            triangles: self.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect(),
        }
    }
    /// The mesh moved by `offset` (world units).
    pub fn translated(&self, offset: DVec3) -> TriMesh {
        TriMesh {
            positions: self.positions.iter().map(|p| *p + offset).collect(),
            triangles: self.triangles.clone(),
        }
    }
    /// Merge vertices with bit-identical positions; returns how many vertices were removed.
    pub fn weld(&mut self) -> usize {
        let mut map: FxHashMap<[u64; 3], u32> = FxHashMap::default();
        let mut remap = Vec::with_capacity(self.positions.len());
        let mut kept = Vec::new();
        for p in &self.positions {
            // +0.0 so that -0.0 and 0.0 weld together.
            let key = [
                (p.x + 0.0).to_bits(),
                (p.y + 0.0).to_bits(),
                (p.z + 0.0).to_bits(),
            ];
            let id = *map.entry(key).or_insert_with(|| {
                kept.push(*p);
                kept.len() as u32 - 1
            });
            remap.push(id);
        }
        let removed = self.positions.len() - kept.len();
        self.positions = kept;
        for t in &mut self.triangles {
            *t = [
                remap[t[0] as usize],
                remap[t[1] as usize],
                remap[t[2] as usize],
            ];
        }
        removed
    }
    /// Drop triangles with zero area (repeated corners or collinear points); returns how many.
    pub fn remove_degenerate(&mut self) -> usize {
        let before = self.triangles.len();
        let pos = &self.positions;
        self.triangles.retain(|t| {
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return false;
            }
            let (a, b, c) = (pos[t[0] as usize], pos[t[1] as usize], pos[t[2] as usize]);
            (b - a).cross(c - a).length_squared() > 0.0
        });
        before - self.triangles.len()
    }
    /// Enclosed volume by the divergence theorem (world units³; positive for outward orientation).
    pub fn signed_volume(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| {
                let [a, b, c] = self.triangle(t);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }
    /// Number of edges not shared by exactly two triangles of opposite direction (0 for a closed,
    /// consistently oriented manifold mesh).
    pub fn boundary_edge_count(&self) -> usize {
        self.boundary_edges().len()
    }
    /// The edges whose uses do not cancel: `(a, b, k)` with `a < b` and `k` the number of
    /// triangles using `a → b` minus those using `b → a` (never 0), sorted by `(a, b)`.
    pub fn boundary_edges(&self) -> Vec<(u32, u32, i32)> {
        let mut edges: FxHashMap<(u32, u32), i32> = FxHashMap::default();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let (key, s) = if a < b { ((a, b), 1) } else { ((b, a), -1) };
                *edges.entry(key).or_insert(0) += s;
            }
        }
        let mut out: Vec<(u32, u32, i32)> =
            edges.into_iter().filter(|&(_, k)| k != 0).map(|((a, b), k)| (a, b, k)).collect();
        out.sort_unstable();
        out
    }
}

/// Options for `load_obj`.
#[derive(Clone, Debug, Default)]
pub struct ObjOptions {
    /// Keep only the objects/groups with this name (`None` = all of them).
    pub object: Option<String>,
}

/// A loaded OBJ: the merged triangle mesh of the selected objects and what loading did.
#[derive(Clone, Debug)]
pub struct ObjMesh {
    /// The triangle mesh (welded, degenerate triangles removed), world units as in the file.
    pub mesh: TriMesh,
    /// Names of all objects/groups in the file, in file order.
    pub objects: Vec<String>,
    /// Number of vertices after welding.
    pub vertex_count: usize,
    /// Number of triangles kept (after triangulation and dropping degenerate ones).
    pub face_count: usize,
    /// Number of zero-area triangles dropped.
    pub degenerate_dropped: usize,
    /// Number of duplicate vertices merged.
    pub vertices_welded: usize,
    /// What was ignored on the way (unreadable bytes, material libraries): geometry loads anyway.
    pub warnings: Vec<String>,
}

/// Load an OBJ file: polygons are triangulated ([`polygon::triangulate`]: small convex ones as
/// fans, others by a sweep line in O(n log n); outlines that cross themselves are refused with
/// the face's line, [`MeshError::BadPolygon`]), all objects/groups are merged or one is picked.
///
/// Files as exporters write them load: a UTF-8 byte-order mark is skipped, bytes that are not
/// UTF-8 (Latin-1 names and comments) are read as U+FFFD, and materials are never needed — a
/// missing or broken material library, or a `usemtl` without a name, is a warning in
/// [`ObjMesh::warnings`]. Coordinates are parsed in f64.
pub fn load_obj(path: impl AsRef<Path>, opts: &ObjOptions) -> Result<ObjMesh, MeshError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut warnings = Vec::new();
    let text = match String::from_utf8(bytes) {
        Ok(s) => s,
        Err(e) => {
            warnings.push(format!(
                "{}: not UTF-8 (first bad byte at offset {}): names and comments read with replacement characters",
                path.display(),
                e.utf8_error().valid_up_to()
            ));
            String::from_utf8_lossy(e.as_bytes()).into_owned()
        }
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    for (ln, l) in text.lines().enumerate() {
        let l = l.trim_start_matches('\u{feff}').trim();
        if let Some(lib) = l.strip_prefix("mtllib").filter(|r| r.starts_with(char::is_whitespace)) {
            let lib = lib.split('#').next().unwrap_or("").trim();
            if !lib.is_empty() && !dir.join(lib).is_file() {
                warnings.push(format!(
                    "{}:{}: material library {lib:?} not found: materials are ignored (level sets need none)",
                    path.display(),
                    ln + 1
                ));
            }
        }
    }
    let mut m = load_obj_str(&text, path, opts)?;
    warnings.append(&mut m.warnings);
    m.warnings = warnings;
    Ok(m)
}

/// Load OBJ text; `path` is only used to name the source in errors and warnings. Material
/// statements (`mtllib`, `usemtl`) are skipped (the geometry needs none), and so are point and
/// line elements (`p`, `l`).
pub fn load_obj_str(text: &str, path: &Path, opts: &ObjOptions) -> Result<ObjMesh, MeshError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let face_lines = scan_obj(text, path)?;
    let mut warnings = Vec::new();
    // Blank material statements (keeping the line count), so no material can break the geometry.
    // Point and line elements are not surfaces (the parser would make a triangle of `l a b c`).
    let blanked = |l: &str| matches!(l.split_whitespace().next().unwrap_or(""), "usemtl" | "mtllib" | "l" | "p");
    let mut blank_any = false;
    for (ln, l) in text.lines().enumerate() {
        if !blanked(l) {
            continue;
        }
        blank_any = true;
        if l.split_whitespace().next() == Some("usemtl")
            && l.split('#').next().unwrap_or("").split_whitespace().nth(1).is_none()
        {
            warnings.push(format!("{}:{}: `usemtl` without a material name: ignored", path.display(), ln + 1));
        }
    }
    // A copy only when some line is blanked (most files have none).
    let cleaned: String = if blank_any {
        text.lines().map(|l| if blanked(l) { "#\n".to_string() } else { format!("{l}\n") }).collect()
    } else {
        String::new()
    };
    let text = if blank_any { cleaned.as_str() } else { text };
    let load = tobj::LoadOptions {
        // Polygons are triangulated here (`polygon::triangulate`), not by tobj's fan.
        triangulate: false,
        single_index: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let mut reader = std::io::BufReader::new(text.as_bytes());
    let (models, _materials) =
        tobj::load_obj_buf(&mut reader, &load, |_| Ok((Vec::new(), Default::default()))).map_err(
            |e| MeshError::Parse {
                path: path.to_path_buf(),
                message: e.to_string(),
            },
        )?;
    let mut objects: Vec<String> = Vec::new();
    for m in &models {
        if !objects.contains(&m.name) {
            objects.push(m.name.clone());
        }
    }
    if let Some(name) = &opts.object
        && !models.iter().any(|m| &m.name == name)
    {
        return Err(MeshError::NoSuchObject {
            path: path.to_path_buf(),
            name: name.clone(),
            available: objects,
        });
    }
    // Each model's first face among all faces of three or more corners (models and their faces
    // come in file order), to name a face's line in errors.
    let mut first_face = Vec::with_capacity(models.len());
    let mut faces_before = 0usize;
    for m in &models {
        first_face.push(faces_before);
        faces_before += m.mesh.face_arities.iter().filter(|&&k| k >= 3).count();
    }
    let mut mesh = TriMesh::default();
    for (mi, m) in models.iter().enumerate() {
        if opts.object.as_ref().is_some_and(|name| &m.name != name) {
            continue;
        }
        let p = &m.mesh.positions;
        let positions: Vec<DVec3> = p
            .chunks_exact(3)
            .map(|c| DVec3::new(c[0], c[1], c[2]))
            .collect();
        let idx = &m.mesh.indices;
        // Without arities every face is a triangle.
        let triangles = if m.mesh.face_arities.is_empty() {
            idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
        } else {
            let mut tris = Vec::with_capacity(idx.len());
            let mut start = 0usize;
            let mut face = first_face[mi];
            for &k in &m.mesh.face_arities {
                let end = (start + k as usize).min(idx.len());
                let t = polygon::triangulate(&positions, &idx[start..end]).map_err(|problem| {
                    let at = match face_lines.get(face) {
                        Some(&(line, corners)) if corners == end - start => line.to_string(),
                        _ => format!("face {}", face + 1),
                    };
                    MeshError::BadPolygon { path: path.to_path_buf(), at, problem }
                })?;
                tris.extend(t);
                face += usize::from(k >= 3);
                start = end;
            }
            tris
        };
        mesh.append(&TriMesh { positions, triangles });
    }
    let vertices_welded = mesh.weld();
    let degenerate_dropped = mesh.remove_degenerate();
    if mesh.triangles.is_empty() {
        return Err(MeshError::AllDegenerate {
            path: path.to_path_buf(),
            dropped: degenerate_dropped,
        });
    }
    // Drop vertices no triangle uses (e.g. from other objects' shared vertex list).
    compact_vertices(&mut mesh);
    Ok(ObjMesh {
        vertex_count: mesh.positions.len(),
        face_count: mesh.triangles.len(),
        mesh,
        objects,
        degenerate_dropped,
        vertices_welded,
        warnings,
    })
}

/// Remove vertices that no triangle refers to.
fn compact_vertices(mesh: &mut TriMesh) {
    let mut remap = vec![u32::MAX; mesh.positions.len()];
    let mut kept = Vec::new();
    for t in &mut mesh.triangles {
        for i in t.iter_mut() {
            if remap[*i as usize] == u32::MAX {
                remap[*i as usize] = kept.len() as u32;
                kept.push(mesh.positions[*i as usize]);
            }
            *i = remap[*i as usize];
        }
    }
    mesh.positions = kept;
}

/// Line-by-line check of the OBJ text for the errors the parser reports without a line number;
/// returns the line and corner count of every face of three or more corners, in file order.
fn scan_obj(text: &str, path: &Path) -> Result<Vec<(usize, usize)>, MeshError> {
    let malformed = |line: usize, message: String| MeshError::Malformed {
        path: path.to_path_buf(),
        line,
        message,
    };
    let total_vertices = text
        .lines()
        .filter(|l| l.split_whitespace().next() == Some("v"))
        .count();
    let mut face_lines = Vec::new();
    let (mut nv, mut faces, mut points, mut lines, mut any) =
        (0usize, 0usize, 0usize, 0usize, false);
    for (ln, raw) in text.lines().enumerate() {
        let ln = ln + 1;
        let l = raw.split('#').next().unwrap_or("");
        let mut tok = l.split_whitespace();
        let Some(kw) = tok.next() else { continue };
        any = true;
        let args: Vec<&str> = tok.collect();
        match kw {
            "v" | "vn" | "vt" => {
                let need = if kw == "vt" { 1 } else { 3 };
                if args.len() < need {
                    return Err(malformed(
                        ln,
                        format!("`{kw}` needs {need} numbers, found {}", args.len()),
                    ));
                }
                let mut vals = Vec::with_capacity(args.len());
                for a in &args {
                    match a.parse::<f64>() {
                        Ok(x) => vals.push(x),
                        Err(_) => return Err(malformed(ln, format!("`{a}` is not a number"))),
                    }
                }
                if kw == "v" {
                    // Only x, y, z (and an optional w) are coordinates; further values are colours.
                    if vals.iter().take(4).any(|x| !x.is_finite()) {
                        return Err(MeshError::NonFinite {
                            path: path.to_path_buf(),
                            line: ln,
                        });
                    }
                    nv += 1;
                }
            }
            "f" | "l" | "p" => {
                if args.is_empty() {
                    return Err(malformed(ln, format!("`{kw}` without vertices")));
                }
                for a in &args {
                    let first = a.split('/').next().unwrap_or("");
                    let idx: i64 = first
                        .parse()
                        .map_err(|_| malformed(ln, format!("bad vertex reference `{a}`")))?;
                    // Positive indices may refer to any vertex of the file, negative ones count back
                    // from the vertices read so far.
                    let (ok, range) = if idx > 0 {
                        (idx as usize <= total_vertices, total_vertices)
                    } else if idx < 0 {
                        (idx.unsigned_abs() as usize <= nv, nv)
                    } else {
                        return Err(malformed(
                            ln,
                            "vertex index 0 (OBJ indices start at 1)".into(),
                        ));
                    };
                    if !ok {
                        return Err(MeshError::IndexOutOfRange {
                            path: path.to_path_buf(),
                            line: ln,
                            index: idx,
                            vertex_count: range,
                        });
                    }
                }
                match (kw, args.len()) {
                    ("p", n) => points += n,
                    ("l", _) | ("f", 2) => lines += 1,
                    ("f", 1) => points += 1,
                    (_, n) => {
                        faces += 1;
                        face_lines.push((ln, n));
                    }
                }
            }
            _ => {}
        }
    }
    if !any {
        return Err(MeshError::Empty {
            path: path.to_path_buf(),
        });
    }
    if faces == 0 {
        return Err(MeshError::NoFaces {
            path: path.to_path_buf(),
            vertices: nv,
            points,
            lines,
        });
    }
    Ok(face_lines)
}
