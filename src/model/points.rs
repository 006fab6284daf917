//! Point clouds from the files users have: PLY (ASCII or binary, little or big endian) and CSV
//! (a header row naming the columns), with the attributes modeling reads: position `P`
//! (`x,y,z`), velocity `v` (`vx,vy,vz`, world units per second), `pscale` (radius, world units),
//! `density` and colour `Cd` (`r,g,b` or `red,green,blue`; 8-bit PLY colours are divided by 255).
//!
//! Every value is checked: non-finite positions, negative radii or densities, ragged rows and
//! unknown property types are errors naming the file and the line (CSV) or element (PLY).

use glam::DVec3;
use std::io::{BufRead, Read};
use std::path::Path;

/// Points with optional per-point attributes (each `Some` vector has one entry per point).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// World positions.
    pub p: Vec<DVec3>,
    /// Velocities, world units per second.
    pub v: Option<Vec<DVec3>>,
    /// Radii, world units.
    pub pscale: Option<Vec<f64>>,
    /// Densities (mass per point when splatted).
    pub density: Option<Vec<f64>>,
    /// Colours, linear RGB.
    pub cd: Option<Vec<DVec3>>,
}

/// Errors reading a point file.
#[derive(Debug, thiserror::Error)]
pub enum PointsError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The contents are malformed.
    #[error("{path}: {message}")]
    Format {
        /// The file (and line where known).
        path: String,
        /// What is wrong.
        message: String,
    },
}

fn fmt_err(path: &Path, message: impl Into<String>) -> PointsError {
    PointsError::Format { path: path.display().to_string(), message: message.into() }
}

impl PointCloud {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.p.len()
    }
    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.p.is_empty()
    }

    /// Check every attribute's length and range; `what` names the cloud in errors.
    pub fn validate(&self, what: &str) -> Result<(), String> {
        let n = self.p.len();
        if n == 0 {
            return Err(format!("{what}: no points"));
        }
        if let Some(i) = self.p.iter().position(|p| !p.is_finite()) {
            return Err(format!("{what}: point {} has a non-finite position {}", i + 1, self.p[i]));
        }
        let len_ok = |l: Option<usize>, name: &str| match l {
            Some(k) if k != n => Err(format!("{what}: {name} has {k} values for {n} points")),
            _ => Ok(()),
        };
        len_ok(self.v.as_ref().map(Vec::len), "v")?;
        len_ok(self.pscale.as_ref().map(Vec::len), "pscale")?;
        len_ok(self.density.as_ref().map(Vec::len), "density")?;
        len_ok(self.cd.as_ref().map(Vec::len), "Cd")?;
        if let Some(v) = &self.v
            && let Some(i) = v.iter().position(|x| !x.is_finite())
        {
            return Err(format!("{what}: point {} has a non-finite velocity {}", i + 1, v[i]));
        }
        for (name, vals) in [("pscale", &self.pscale), ("density", &self.density)] {
            if let Some(v) = vals
                && let Some(i) = v.iter().position(|x| !(x.is_finite() && *x >= 0.0))
            {
                return Err(format!("{what}: point {} has {name} {} (must be finite and ≥ 0)", i + 1, v[i]));
            }
        }
        if let Some(c) = &self.cd
            && let Some(i) = c.iter().position(|x| !(x.is_finite() && x.cmpge(DVec3::ZERO).all()))
        {
            return Err(format!("{what}: point {} has colour {} (must be finite and ≥ 0)", i + 1, c[i]));
        }
        Ok(())
    }
}

/// Columns of a point file mapped to attributes.
#[derive(Default)]
struct Columns {
    p: [Option<usize>; 3],
    v: [Option<usize>; 3],
    cd: [Option<usize>; 3],
    pscale: Option<usize>,
    density: Option<usize>,
}

impl Columns {
    fn from_names(names: &[String]) -> Self {
        let find = |cands: &[&str]| names.iter().position(|n| cands.iter().any(|c| n.eq_ignore_ascii_case(c)));
        Columns {
            p: [find(&["x", "P.x", "Px"]), find(&["y", "P.y", "Py"]), find(&["z", "P.z", "Pz"])],
            v: [find(&["vx", "v.x"]), find(&["vy", "v.y"]), find(&["vz", "v.z"])],
            cd: [find(&["r", "red", "Cd.r", "Cdr"]), find(&["g", "green", "Cd.g", "Cdg"]), find(&["b", "blue", "Cd.b", "Cdb"])],
            pscale: find(&["pscale", "radius", "r_scale"]),
            density: find(&["density", "mass"]),
        }
    }

    fn triple(c: &[Option<usize>; 3]) -> Option<[usize; 3]> {
        Some([c[0]?, c[1]?, c[2]?])
    }

    /// Append one record's values to `pc`.
    fn push(&self, pc: &mut PointCloud, row: &[f64], colour_scale: f64) {
        let t = |c: [usize; 3]| DVec3::new(row[c[0]], row[c[1]], row[c[2]]);
        if let Some(c) = Self::triple(&self.p) {
            pc.p.push(t(c));
        }
        if let (Some(c), Some(v)) = (Self::triple(&self.v), pc.v.as_mut()) {
            v.push(t(c));
        }
        if let (Some(c), Some(v)) = (Self::triple(&self.cd), pc.cd.as_mut()) {
            v.push(t(c) * colour_scale);
        }
        if let (Some(c), Some(v)) = (self.pscale, pc.pscale.as_mut()) {
            v.push(row[c]);
        }
        if let (Some(c), Some(v)) = (self.density, pc.density.as_mut()) {
            v.push(row[c]);
        }
    }

    fn empty_cloud(&self) -> PointCloud {
        PointCloud {
            p: Vec::new(),
            v: Self::triple(&self.v).map(|_| Vec::new()),
            pscale: self.pscale.map(|_| Vec::new()),
            density: self.density.map(|_| Vec::new()),
            cd: Self::triple(&self.cd).map(|_| Vec::new()),
        }
    }
}

/// Read a CSV point file: a header row, then one point per row (comma-separated numbers).
pub fn load_csv(path: &Path) -> Result<PointCloud, PointsError> {
    let mut rd = csv::ReaderBuilder::new().trim(csv::Trim::All).from_path(path).map_err(|e| match e.into_kind() {
        csv::ErrorKind::Io(source) => PointsError::Io { path: path.display().to_string(), source },
        k => fmt_err(path, format!("{k:?}")),
    })?;
    let names: Vec<String> = rd.headers().map_err(|e| fmt_err(path, e.to_string()))?.iter().map(str::to_string).collect();
    let cols = Columns::from_names(&names);
    if Columns::triple(&cols.p).is_none() {
        return Err(fmt_err(path, format!("the header {names:?} has no x, y, z columns")));
    }
    let mut pc = cols.empty_cloud();
    let mut row = Vec::new();
    for (k, rec) in rd.records().enumerate() {
        let line = k + 2;
        let rec = rec.map_err(|e| fmt_err(path, format!("line {line}: {e}")))?;
        if rec.len() != names.len() {
            return Err(fmt_err(path, format!("line {line}: {} fields, the header has {}", rec.len(), names.len())));
        }
        row.clear();
        for (c, f) in rec.iter().enumerate() {
            row.push(f.parse::<f64>().map_err(|_| fmt_err(path, format!("line {line}, column '{}': '{f}' is not a number", names[c])))?);
        }
        cols.push(&mut pc, &row, 1.0);
    }
    Ok(pc)
}

/// Scalar types a PLY property may have.
#[derive(Clone, Copy, Debug)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl PlyType {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => PlyType::I8,
            "uchar" | "uint8" => PlyType::U8,
            "short" | "int16" => PlyType::I16,
            "ushort" | "uint16" => PlyType::U16,
            "int" | "int32" => PlyType::I32,
            "uint" | "uint32" => PlyType::U32,
            "float" | "float32" => PlyType::F32,
            "double" | "float64" => PlyType::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            PlyType::I8 | PlyType::U8 => 1,
            PlyType::I16 | PlyType::U16 => 2,
            PlyType::I32 | PlyType::U32 | PlyType::F32 => 4,
            PlyType::F64 => 8,
        }
    }
    fn read(self, b: &[u8], big: bool) -> f64 {
        macro_rules! rd {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().expect("sized");
                (if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
            }};
        }
        match self {
            PlyType::I8 => b[0] as i8 as f64,
            PlyType::U8 => b[0] as f64,
            PlyType::I16 => rd!(i16, 2),
            PlyType::U16 => rd!(u16, 2),
            PlyType::I32 => rd!(i32, 4),
            PlyType::U32 => rd!(u32, 4),
            PlyType::F32 => rd!(f32, 4),
            PlyType::F64 => rd!(f64, 8),
        }
    }
}

/// Read a PLY file's `vertex` element (ASCII, binary little or big endian). Other elements
/// (faces, ...) after the vertices are ignored; list properties on the vertex element are errors.
pub fn load_ply(path: &Path) -> Result<PointCloud, PointsError> {
    let io = |source| PointsError::Io { path: path.display().to_string(), source };
    let f = std::fs::File::open(path).map_err(io)?;
    // Refuse a vertex count the file cannot hold before allocating for it.
    let file_len = f.metadata().map_err(io)?.len();
    let mut r = std::io::BufReader::new(f);
    let mut line = String::new();
    r.read_line(&mut line).map_err(io)?;
    if line.trim_end() != "ply" {
        return Err(fmt_err(path, "not a PLY file (the first line is not 'ply')"));
    }
    let (mut format, mut count, mut props, mut in_vertex, mut before) = (String::new(), None::<u64>, Vec::new(), false, 0usize);
    loop {
        line.clear();
        if r.read_line(&mut line).map_err(io)? == 0 {
            return Err(fmt_err(path, "the header has no end_header"));
        }
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", f, _] => format = f.to_string(),
            ["element", "vertex", n] => {
                count = Some(n.parse().map_err(|_| fmt_err(path, format!("vertex count '{n}' is not a number")))?);
                in_vertex = true;
            }
            ["element", ..] => {
                if count.is_none() {
                    before += 1;
                }
                in_vertex = false;
            }
            ["property", "list", ..] if in_vertex => return Err(fmt_err(path, "list properties on the vertex element are not supported")),
            ["property", t, name] if in_vertex => {
                let ty = PlyType::parse(t).ok_or_else(|| fmt_err(path, format!("vertex property '{name}' has unknown type '{t}'")))?;
                props.push((name.to_string(), ty));
            }
            ["end_header"] => break,
            _ => {}
        }
    }
    if before > 0 {
        return Err(fmt_err(path, "elements before 'vertex' are not supported"));
    }
    let n = count.ok_or_else(|| fmt_err(path, "no vertex element"))?;
    let names: Vec<String> = props.iter().map(|p| p.0.clone()).collect();
    let cols = Columns::from_names(&names);
    if Columns::triple(&cols.p).is_none() {
        return Err(fmt_err(path, format!("the vertex element {names:?} has no x, y, z properties")));
    }
    let colour_scale = match cols.cd[0].map(|c| props[c].1) {
        Some(PlyType::U8) => 1.0 / 255.0,
        Some(PlyType::U16) => 1.0 / 65535.0,
        _ => 1.0,
    };
    let stride: usize = props.iter().map(|p| p.1.size()).sum();
    let binary = format.starts_with("binary");
    if binary && n.saturating_mul(stride as u64) > file_len || !binary && n > file_len {
        return Err(fmt_err(path, format!("{n} vertices cannot fit in a file of {file_len} bytes")));
    }
    let mut pc = cols.empty_cloud();
    let mut row = vec![0.0; props.len()];
    match format.as_str() {
        "ascii" => {
            for k in 0..n {
                line.clear();
                if r.read_line(&mut line).map_err(io)? == 0 {
                    return Err(fmt_err(path, format!("the file ends after {k} of {n} vertices")));
                }
                let mut it = line.split_whitespace();
                for (c, v) in row.iter_mut().enumerate() {
                    let t = it.next().ok_or_else(|| fmt_err(path, format!("vertex {}: {} values, expected {}", k + 1, c, props.len())))?;
                    *v = t.parse().map_err(|_| fmt_err(path, format!("vertex {}: '{t}' is not a number", k + 1)))?;
                }
                cols.push(&mut pc, &row, colour_scale);
            }
        }
        "binary_little_endian" | "binary_big_endian" => {
            let big = format == "binary_big_endian";
            let mut buf = vec![0u8; stride];
            for k in 0..n {
                r.read_exact(&mut buf).map_err(|_| fmt_err(path, format!("the file ends after {k} of {n} vertices")))?;
                let mut off = 0;
                for (c, (_, ty)) in props.iter().enumerate() {
                    row[c] = ty.read(&buf[off..], big);
                    off += ty.size();
                }
                cols.push(&mut pc, &row, colour_scale);
            }
        }
        f => return Err(fmt_err(path, format!("unknown PLY format '{f}'"))),
    }
    Ok(pc)
}

/// Read a point file by its extension: `.ply` or `.csv`.
pub fn load_points(path: &Path) -> Result<PointCloud, PointsError> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("ply") => load_ply(path),
        Some("csv") => load_csv(path),
        _ => Err(fmt_err(path, "unknown point file type: expected .ply or .csv")),
    }
}
