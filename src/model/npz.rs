//! NumPy `.npz` model files: a reader for the archives written by
//! `numpy.savez` / `numpy.savez_compressed`, and the mapping of their named arrays onto the
//! fields of squall's model format ([`NpzModel`]).
//!
//! This module owns three layers, bottom up:
//!
//! * **ZIP container** ([`read_npz`]): the `zip` crate (stored and deflated entries, ZIP64,
//!   CRC-32 checked), with the decompressed size of each entry and of the whole archive
//!   capped ([`MAX_ENTRY_BYTES`], [`MAX_ARCHIVE_BYTES`]) so that a hostile file cannot make
//!   it allocate without bound.
//! * **`.npy` arrays** ([`parse_npy`]): format versions 1.0/2.0/3.0, numeric dtypes of either
//!   byte order converted to `f64`, bools, fixed-width unicode (and byte) strings, C or
//!   Fortran order (always returned in C order). Object (pickled) arrays are refused: loading
//!   them would mean running a pickle interpreter.
//! * **Model fields** ([`model_from_npz`]): entries `A`, `B`, `C`, `D`, `dt`, `states`,
//!   `inputs`, `outputs`, `disturbance_inputs`, with the same strictness as the JSON format
//!   (unknown entries are errors). It does not cross-check sizes or names: the caller
//!   validates the model exactly as it does for JSON files.
//!
//! Nothing here panics on malformed input: every problem is an `Err(String)` that names the
//! entry and what was expected versus found.

use std::collections::BTreeMap;

/// One array from an .npy entry.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyArray {
    /// Float data (from '<f8', '<f4', '<f2', '<i8', '<i4', '|b1', '<u8' ... of either byte
    /// order, converted to f64), row-major (C order; Fortran-order input is converted), with
    /// its shape.
    Numbers {
        /// Dimensions, outermost first; empty for a 0-d scalar.
        shape: Vec<usize>,
        /// The elements in row-major (C) order; `shape`'s product of them.
        data: Vec<f64>,
    },
    /// Strings ('<U{n}': UTF-32, NUL-padded fixed width; also '|S{n}' bytes as UTF-8),
    /// row-major, with its shape.
    Strings {
        /// Dimensions, outermost first; empty for a 0-d scalar.
        shape: Vec<usize>,
        /// The elements in row-major (C) order, trailing NUL padding removed.
        data: Vec<String>,
    },
}

/// Formats a shape the way numpy prints it: `()`, `(3,)`, `(2, 3)`.
fn fmt_shape(shape: &[usize]) -> String {
    match shape {
        [] => "()".to_string(),
        [n] => format!("({n},)"),
        _ => {
            let parts: Vec<String> = shape.iter().map(usize::to_string).collect();
            format!("({})", parts.join(", "))
        }
    }
}

/// Describes an array for error messages, e.g. "a numeric array of shape (3,)".
fn describe(arr: &NpyArray) -> String {
    match arr {
        NpyArray::Numbers { shape, .. } => format!("a numeric array of shape {}", fmt_shape(shape)),
        NpyArray::Strings { shape, .. } => format!("a string array of shape {}", fmt_shape(shape)),
    }
}

// ---------------------------------------------------------------------------------------
// Byte reading
// ---------------------------------------------------------------------------------------

/// Bounds-checked little-endian cursor; every read failure says what was being read.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    what: String,
}

impl<'a> Reader<'a> {
    fn at(buf: &'a [u8], pos: usize, what: impl Into<String>) -> Self {
        Reader { buf, pos, what: what.into() }
    }

    fn bytes(&mut self, n: usize) -> Result<&'a [u8], String> {
        let slice = self.pos.checked_add(n).and_then(|end| self.buf.get(self.pos..end));
        match slice {
            Some(s) => {
                self.pos += n;
                Ok(s)
            }
            None => Err(format!(
                "{}: truncated: needs {n} bytes at offset {}, only {} available",
                self.what,
                self.pos,
                self.buf.len().saturating_sub(self.pos)
            )),
        }
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        Ok(to_array(self.bytes(N)?))
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(u8::from_le_bytes(self.array()?))
    }

    fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    fn rest(&self) -> &'a [u8] {
        self.buf.get(self.pos..).unwrap_or(&[])
    }
}

/// Copies up to `N` bytes into an array (callers pass exactly `N`; zipping keeps it
/// panic-free regardless).
fn to_array<const N: usize>(s: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    for (d, b) in a.iter_mut().zip(s) {
        *d = *b;
    }
    a
}

/// Converts a 64-bit size or offset from the archive to `usize`.
fn to_usize(v: u64, what: &str) -> Result<usize, String> {
    usize::try_from(v).map_err(|_| format!("{what} {v} does not fit in memory on this platform"))
}

// ---------------------------------------------------------------------------------------
// ZIP container (the `zip` crate)
// ---------------------------------------------------------------------------------------

/// Cap on the decompressed size of one entry. A model's matrices are kilobytes; the cap is
/// far above any real model (a 5000 × 5000 `A` is 200 MB) and keeps a deflate bomb, whose
/// output can be ~1000× its input, from exhausting memory.
pub const MAX_ENTRY_BYTES: u64 = 256 << 20;
/// Cap on the decompressed size of all entries together (same reason as [`MAX_ENTRY_BYTES`]).
pub const MAX_ARCHIVE_BYTES: u64 = 512 << 20;
/// Local-file-header signature `PK\x03\x04`: a file that starts with it but has no end
/// record is a zip cut short, not some other kind of file.
const ZIP_MAGIC: &[u8] = b"PK\x03\x04";

/// Says what is wrong with an archive the `zip` crate could not open.
fn open_error(bytes: &[u8], err: &zip::result::ZipError) -> String {
    let eocd_missing = matches!(err, zip::result::ZipError::InvalidArchive(m)
        if m.contains("EOCD") || m.contains("end of central directory"));
    match (bytes.starts_with(ZIP_MAGIC), eocd_missing) {
        (true, true) => format!(
            "truncated zip archive: the end-of-central-directory record was not found \
             ({} bytes; the file may be cut short)",
            bytes.len()
        ),
        (false, _) if eocd_missing || bytes.len() < 22 => format!(
            "not a zip archive: no end-of-central-directory record found in {} bytes (an .npz \
             is the zip archive numpy.savez writes)",
            bytes.len()
        ),
        _ => format!("corrupt zip archive: {err}"),
    }
}

/// Says what went wrong reading one entry's data.
fn read_error(name: &str, err: &std::io::Error) -> String {
    let text = err.to_string();
    if text.contains("checksum") {
        format!(
            "entry '{name}': CRC-32 mismatch: the data does not match its checksum; the file is corrupt"
        )
    } else if err.kind() == std::io::ErrorKind::UnexpectedEof || text.contains("end of file") {
        format!("entry '{name}': truncated data (the file may be cut short): {text}")
    } else {
        format!("entry '{name}': data is corrupt: {text}")
    }
}

/// Every entry of a zip archive as (name, uncompressed bytes), in central-directory order.
///
/// Only the methods numpy writes are read (0 = stored, 8 = deflate); the declared sizes are
/// checked against [`MAX_ENTRY_BYTES`] and [`MAX_ARCHIVE_BYTES`] before anything is inflated,
/// and no entry is read past its declared size, so memory stays bounded whatever the file
/// claims. The `zip` crate checks every entry's CRC-32 (a stored entry has no other
/// integrity check: a flipped byte in a matrix would otherwise be read as another number).
fn zip_entries(bytes: &[u8]) -> Result<Vec<(String, Vec<u8>)>, String> {
    use std::io::Read;
    use zip::CompressionMethod;

    let mut archive =
        zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| open_error(bytes, &e))?;
    if archive.has_duplicate_names() {
        // The crate keeps one entry per name, so the repeated name itself is no longer known.
        let listed: Vec<String> =
            archive.file_names().filter_map(Result::ok).map(|n| n.into_owned()).collect();
        return Err(format!(
            "the central directory lists an entry name more than once (entries: {}); numpy \
             never writes that: the file is corrupt",
            listed.join(", ")
        ));
    }
    let mut out = Vec::new();
    let mut total = 0u64;
    for i in 0..archive.len() {
        let meta = archive.by_index_data(i).map_err(|e| format!("entry {i}: {e}"))?;
        let name = match meta.name() {
            Ok(n) => n.into_owned(),
            Err(e) => return Err(format!("entry {i}: its name is not readable: {e}")),
        };
        if meta.encrypted() {
            return Err(format!("entry '{name}': encrypted zip entries are not supported"));
        }
        match meta.compression() {
            CompressionMethod::Stored | CompressionMethod::Deflated => {}
            #[allow(deprecated, reason = "the only way to get the number of an unknown method")]
            CompressionMethod::Unsupported(m) => {
                return Err(format!(
                    "entry '{name}': compression method {m} ({}) is not supported (expected 0 = \
                     stored or 8 = deflate, as numpy writes)",
                    CompressionMethod::name_from_u16(m)
                ));
            }
            other => {
                return Err(format!(
                    "entry '{name}': compression method {other} is not supported (expected \
                     stored or deflate, as numpy writes)"
                ));
            }
        }
        let size = meta.size();
        if size > MAX_ENTRY_BYTES {
            return Err(format!(
                "entry '{name}': declares {size} bytes uncompressed; entries above \
                 {MAX_ENTRY_BYTES} bytes are refused"
            ));
        }
        total = total.saturating_add(size);
        if total > MAX_ARCHIVE_BYTES {
            return Err(format!(
                "the entries declare more than {MAX_ARCHIVE_BYTES} bytes uncompressed in all; \
                 refused"
            ));
        }
        if meta.compression() == CompressionMethod::Deflated && meta.compressed_size() == 0 {
            // Even an empty payload deflates to a few bytes; zero means a broken header.
            return Err(format!("entry '{name}': deflate data is empty (0 compressed bytes)"));
        }
        let mut entry = archive.by_index(i).map_err(|e| format!("entry '{name}': {e}"))?;
        let mut data = Vec::new();
        // One byte past the declared size, so that a stream that inflates to more shows.
        (&mut entry)
            .take(size.saturating_add(1))
            .read_to_end(&mut data)
            .map_err(|e| read_error(&name, &e))?;
        if data.len() as u64 != size {
            return Err(format!(
                "entry '{name}': inflated to {}{} bytes, but {size} were declared; the file is \
                 corrupt",
                data.len(),
                if data.len() as u64 > size { "+" } else { "" }
            ));
        }
        out.push((name, data));
    }
    Ok(out)
}

/// Reads every entry of an .npz archive: (name without the ".npy" suffix, array), in archive
/// order.
///
/// Errors name the entry and what is wrong: a truncated or non-zip file, an unsupported
/// compression method, a CRC mismatch, or an entry that is not a supported `.npy` array.
pub fn read_npz(bytes: &[u8]) -> Result<Vec<(String, NpyArray)>, String> {
    zip_entries(bytes)?
        .into_iter()
        .map(|(name, data)| {
            let key = name.strip_suffix(".npy").unwrap_or(&name).to_string();
            parse_npy(&data).map(|arr| (key, arr)).map_err(|err| format!("entry '{name}': {err}"))
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// .npy header: a Python literal
// ---------------------------------------------------------------------------------------

/// The Python literals that can appear in an .npy header.
#[derive(Debug)]
enum Lit {
    Str(String),
    Int(i128),
    Bool(bool),
    None,
    /// A tuple (`tuple == true`) or a list.
    Seq {
        tuple: bool,
        items: Vec<Lit>,
    },
    Dict(Vec<(Lit, Lit)>),
}

/// Deepest nesting accepted; real headers nest two levels, and the limit keeps a hostile
/// header (`((((...`) from overflowing the stack.
const MAX_LIT_DEPTH: usize = 16;

/// Recursive-descent parser for the `repr()` of a dict of literals.
struct LitParser {
    chars: Vec<char>,
    pos: usize,
}

impl LitParser {
    fn peek(&self) -> Option<char> {
        self.chars.get(self.pos).copied()
    }

    fn next(&mut self) -> Option<char> {
        let c = self.peek();
        if c.is_some() {
            self.pos += 1;
        }
        c
    }

    fn ws(&mut self) {
        while self.peek().is_some_and(char::is_whitespace) {
            self.pos += 1;
        }
    }

    fn err(&self, msg: &str) -> String {
        format!("header: {msg} at character {}", self.pos)
    }

    fn value(&mut self, depth: usize) -> Result<Lit, String> {
        if depth > MAX_LIT_DEPTH {
            return Err(self.err(&format!("nested deeper than {MAX_LIT_DEPTH} levels")));
        }
        self.ws();
        match self.peek() {
            None => Err(self.err("unexpected end")),
            Some('{') => self.dict(depth),
            Some('(') => self.seq(depth, true),
            Some('[') => self.seq(depth, false),
            Some(q @ ('\'' | '"')) => self.string(q),
            Some(c) if c == '-' || c.is_ascii_digit() => self.int(),
            Some(c) if c.is_ascii_alphabetic() => {
                let start = self.pos;
                while self.peek().is_some_and(|c| c.is_ascii_alphanumeric() || c == '_') {
                    self.pos += 1;
                }
                let word: String = self.chars.get(start..self.pos).unwrap_or(&[]).iter().collect();
                match word.as_str() {
                    "True" => Ok(Lit::Bool(true)),
                    "False" => Ok(Lit::Bool(false)),
                    "None" => Ok(Lit::None),
                    _ => Err(self.err(&format!("unexpected name '{word}'"))),
                }
            }
            Some(c) => Err(self.err(&format!("unexpected character {c:?}"))),
        }
    }

    fn dict(&mut self, depth: usize) -> Result<Lit, String> {
        self.pos += 1; // '{'
        let mut items = Vec::new();
        loop {
            self.ws();
            if self.peek() == Some('}') {
                self.pos += 1;
                return Ok(Lit::Dict(items));
            }
            let key = self.value(depth + 1)?;
            self.ws();
            if self.next() != Some(':') {
                return Err(self.err("expected ':' after a dict key"));
            }
            let val = self.value(depth + 1)?;
            items.push((key, val));
            self.ws();
            match self.next() {
                Some(',') => {}
                Some('}') => return Ok(Lit::Dict(items)),
                _ => return Err(self.err("expected ',' or '}' in dict")),
            }
        }
    }

    fn seq(&mut self, depth: usize, tuple: bool) -> Result<Lit, String> {
        let close = if tuple { ')' } else { ']' };
        self.pos += 1; // '(' or '['
        let mut items = Vec::new();
        let mut comma = false;
        loop {
            self.ws();
            if self.peek() == Some(close) {
                self.pos += 1;
                break;
            }
            items.push(self.value(depth + 1)?);
            self.ws();
            match self.next() {
                Some(',') => comma = true,
                Some(c) if c == close => break,
                _ => return Err(self.err(&format!("expected ',' or '{close}'"))),
            }
        }
        // `(5)` is just 5 in Python; only `(5,)` is a tuple.
        if tuple && items.len() == 1 && !comma {
            return Ok(items.pop().unwrap_or(Lit::None));
        }
        Ok(Lit::Seq { tuple, items })
    }

    fn string(&mut self, quote: char) -> Result<Lit, String> {
        self.pos += 1;
        let mut s = String::new();
        loop {
            match self.next() {
                None => return Err(self.err("unterminated string")),
                Some('\\') => match self.next() {
                    None => return Err(self.err("unterminated string")),
                    Some('n') => s.push('\n'),
                    Some('t') => s.push('\t'),
                    Some('r') => s.push('\r'),
                    Some('0') => s.push('\0'),
                    Some(c @ ('\\' | '\'' | '"')) => s.push(c),
                    Some(c) => {
                        s.push('\\');
                        s.push(c);
                    }
                },
                Some(c) if c == quote => return Ok(Lit::Str(s)),
                Some(c) => s.push(c),
            }
        }
    }

    fn int(&mut self) -> Result<Lit, String> {
        let start = self.pos;
        if self.peek() == Some('-') {
            self.pos += 1;
        }
        while self.peek().is_some_and(|c| c.is_ascii_digit()) {
            self.pos += 1;
        }
        let text: String = self.chars.get(start..self.pos).unwrap_or(&[]).iter().collect();
        // Python 2 era numpy wrote long integers as `3L`.
        if matches!(self.peek(), Some('L' | 'l')) {
            self.pos += 1;
        }
        text.parse::<i128>()
            .map(Lit::Int)
            .map_err(|_| self.err(&format!("bad or too large integer '{text}'")))
    }
}

/// The three fields of an .npy header.
struct Header {
    descr: String,
    fortran: bool,
    shape: Vec<usize>,
}

fn parse_header(text: &str) -> Result<Header, String> {
    let mut p = LitParser { chars: text.chars().collect(), pos: 0 };
    let lit = p.value(0)?;
    p.ws();
    if p.pos != p.chars.len() {
        return Err(p.err("unexpected text after the header dict"));
    }
    let Lit::Dict(items) = lit else {
        return Err(format!("header is not a dict: {lit:?}"));
    };
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    for (key, val) in items {
        let Lit::Str(key) = key else {
            return Err(format!("header dict has a non-string key {key:?}"));
        };
        let dup = match key.as_str() {
            "descr" => descr.replace(val).is_some(),
            "fortran_order" => fortran.replace(val).is_some(),
            "shape" => shape.replace(val).is_some(),
            other => {
                return Err(format!(
                    "header has unexpected key '{other}' (expected exactly 'descr', \
                     'fortran_order', 'shape')"
                ));
            }
        };
        if dup {
            return Err(format!("header repeats key '{key}'"));
        }
    }
    let descr = match descr {
        Some(Lit::Str(s)) => s,
        Some(Lit::Seq { .. }) => {
            return Err("structured (record) dtypes are not supported: 'descr' is a list of \
                        fields; save each field as its own array"
                .to_string());
        }
        Some(other) => return Err(format!("header 'descr' must be a string, found {other:?}")),
        None => return Err("header lacks 'descr'".to_string()),
    };
    let fortran = match fortran {
        Some(Lit::Bool(b)) => b,
        Some(other) => {
            return Err(format!("header 'fortran_order' must be True or False, found {other:?}"));
        }
        None => return Err("header lacks 'fortran_order'".to_string()),
    };
    let shape = match shape {
        Some(Lit::Seq { tuple: true, items }) => items
            .iter()
            .map(|d| match d {
                Lit::Int(n) => usize::try_from(*n)
                    .map_err(|_| format!("header 'shape' has an invalid dimension {n}")),
                other => Err(format!("header 'shape' must hold integers, found {other:?}")),
            })
            .collect::<Result<Vec<usize>, String>>()?,
        Some(other) => {
            return Err(format!("header 'shape' must be a tuple of integers, found {other:?}"));
        }
        None => return Err("header lacks 'shape'".to_string()),
    };
    Ok(Header { descr, fortran, shape })
}

// ---------------------------------------------------------------------------------------
// .npy data
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Float,
    Int,
    UInt,
    Bool,
    /// UTF-32 code units, `size` = 4 × characters.
    Unicode,
    /// Raw bytes ('S'), decoded as UTF-8.
    Bytes,
}

struct Dtype {
    kind: Kind,
    big_endian: bool,
    /// Bytes per element.
    size: usize,
}

/// Parses a dtype string such as `<f8`, `>i4`, `|b1`, `<U5`.
fn parse_descr(descr: &str) -> Result<Dtype, String> {
    let mut it = descr.chars();
    let order = it.next();
    let kind = it.next();
    let size_text = it.as_str();
    let big_endian = match order {
        Some('<' | '|') => false,
        Some('>') => true,
        Some('=') => {
            return Err(format!(
                "dtype '{descr}' uses native byte order '=', which does not say which order \
                 the file is in"
            ));
        }
        _ => return Err(format!("dtype '{descr}' does not start with a byte order (<, >, |)")),
    };
    let unsupported = |what: &str| Err(format!("dtype '{descr}': {what} are not supported"));
    let kind = match kind {
        Some('O') => {
            return Err(format!(
                "dtype '{descr}' is an object array (pickled Python objects), which is not \
                 supported; save numbers as a numeric array and names as a unicode string \
                 array (np.array([...], dtype=str))"
            ));
        }
        Some('f') => Kind::Float,
        Some('i') => Kind::Int,
        Some('u') => Kind::UInt,
        Some('b') => Kind::Bool,
        Some('U') => Kind::Unicode,
        Some('S' | 'a') => Kind::Bytes,
        Some('c') => return unsupported("complex numbers"),
        Some('M' | 'm') => return unsupported("datetimes and timedeltas"),
        Some('V') => return unsupported("void (raw or structured) types"),
        _ => return Err(format!("dtype '{descr}' is not recognised")),
    };
    let n: usize =
        size_text.parse().map_err(|_| format!("dtype '{descr}' has no valid item size"))?;
    let size = match kind {
        Kind::Float if matches!(n, 2 | 4 | 8) => n,
        Kind::Int | Kind::UInt if matches!(n, 1 | 2 | 4 | 8) => n,
        Kind::Bool if n == 1 => n,
        Kind::Unicode => n.checked_mul(4).ok_or_else(|| format!("dtype '{descr}' is too wide"))?,
        Kind::Bytes => n,
        _ => return Err(format!("dtype '{descr}': item size {n} is not supported for this kind")),
    };
    // '|' (byte order irrelevant) only makes sense for byte-sized units.
    let unit = if kind == Kind::Unicode {
        4
    } else if kind == Kind::Bytes {
        1
    } else {
        size
    };
    if order == Some('|') && unit > 1 {
        return Err(format!("dtype '{descr}' needs a byte order ('<' or '>'), not '|'"));
    }
    Ok(Dtype { kind, big_endian, size })
}

/// Converts fixed-size elements to f64, reversing bytes for big-endian data first.
fn convert<const N: usize>(data: &[u8], big: bool, f: impl Fn([u8; N]) -> f64) -> Vec<f64> {
    data.chunks_exact(N)
        .map(|chunk| {
            let mut a: [u8; N] = to_array(chunk);
            if big {
                a.reverse();
            }
            f(a)
        })
        .collect()
}

/// IEEE half precision to f64 (exact).
fn f16_to_f64(bits: u16) -> f64 {
    let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((bits >> 10) & 0x1F);
    let mant = f64::from(bits & 0x3FF);
    match exp {
        0 => sign * mant * 2f64.powi(-24),
        31 if mant > 0.0 => f64::NAN,
        31 => sign * f64::INFINITY,
        _ => sign * (1.0 + mant / 1024.0) * 2f64.powi(exp - 15),
    }
}

fn decode_numbers(data: &[u8], dt: &Dtype) -> Vec<f64> {
    let be = dt.big_endian;
    match (dt.kind, dt.size) {
        (Kind::Float, 8) => convert::<8>(data, be, f64::from_le_bytes),
        (Kind::Float, 4) => convert::<4>(data, be, |b| f64::from(f32::from_le_bytes(b))),
        (Kind::Float, _) => convert::<2>(data, be, |b| f16_to_f64(u16::from_le_bytes(b))),
        // i64/u64 beyond 2^53 round to the nearest f64: model data is real-valued anyway.
        (Kind::Int, 8) => convert::<8>(data, be, |b| i64::from_le_bytes(b) as f64),
        (Kind::Int, 4) => convert::<4>(data, be, |b| f64::from(i32::from_le_bytes(b))),
        (Kind::Int, 2) => convert::<2>(data, be, |b| f64::from(i16::from_le_bytes(b))),
        (Kind::Int, _) => convert::<1>(data, be, |b| f64::from(i8::from_le_bytes(b))),
        (Kind::UInt, 8) => convert::<8>(data, be, |b| u64::from_le_bytes(b) as f64),
        (Kind::UInt, 4) => convert::<4>(data, be, |b| f64::from(u32::from_le_bytes(b))),
        (Kind::UInt, 2) => convert::<2>(data, be, |b| f64::from(u16::from_le_bytes(b))),
        (Kind::UInt, _) => convert::<1>(data, be, |b| f64::from(b[0])),
        // numpy treats any non-zero byte as True.
        _ => convert::<1>(data, be, |b| if b[0] != 0 { 1.0 } else { 0.0 }),
    }
}

fn decode_strings(data: &[u8], dt: &Dtype) -> Result<Vec<String>, String> {
    if dt.size == 0 {
        // Zero-width strings carry no bytes; refusing non-empty ones keeps a tiny file from
        // asking for billions of empty strings.
        return if data.is_empty() {
            Ok(Vec::new())
        } else {
            Err("zero-width string dtype with data".to_string())
        };
    }
    data.chunks_exact(dt.size)
        .enumerate()
        .map(|(i, item)| {
            if dt.kind == Kind::Bytes {
                let len = item.iter().rposition(|&b| b != 0).map_or(0, |p| p + 1);
                let bytes = item.get(..len).unwrap_or(&[]);
                return String::from_utf8(bytes.to_vec())
                    .map_err(|_| format!("byte string element {i} is not valid UTF-8"));
            }
            let units: Vec<u32> = item
                .chunks_exact(4)
                .map(|c| {
                    let a: [u8; 4] = to_array(c);
                    if dt.big_endian { u32::from_be_bytes(a) } else { u32::from_le_bytes(a) }
                })
                .collect();
            // Fixed width: shorter strings are padded with trailing NULs.
            let len = units.iter().rposition(|&u| u != 0).map_or(0, |p| p + 1);
            units
                .iter()
                .take(len)
                .map(|&u| {
                    char::from_u32(u).ok_or_else(|| {
                        format!("string element {i} holds 0x{u:x}, which is not a Unicode scalar")
                    })
                })
                .collect()
        })
        .collect()
}

/// Reorders column-major (Fortran) data to row-major: the first axis varies fastest in the
/// input, the last axis fastest in the output.
fn fortran_to_c<T: Clone>(data: Vec<T>, shape: &[usize]) -> Result<Vec<T>, String> {
    if shape.len() < 2 || data.is_empty() {
        return Ok(data);
    }
    let mut strides = Vec::with_capacity(shape.len());
    let mut stride = 1usize;
    for &d in shape {
        strides.push(stride);
        stride = stride.saturating_mul(d);
    }
    let mut index = vec![0usize; shape.len()];
    let mut out = Vec::with_capacity(data.len());
    for _ in 0..data.len() {
        let offset: usize = index.iter().zip(&strides).map(|(i, s)| i * s).sum();
        let item = data.get(offset).ok_or("internal error: Fortran index out of range")?;
        out.push(item.clone());
        for (i, &d) in index.iter_mut().zip(shape).rev() {
            *i += 1;
            if *i < d {
                break;
            }
            *i = 0;
        }
    }
    Ok(out)
}

/// Parses one .npy file (format versions 1.0, 2.0, 3.0).
///
/// Numeric data of any supported dtype becomes [`NpyArray::Numbers`], unicode and byte
/// strings [`NpyArray::Strings`]; both are returned in row-major order whatever the file's
/// `fortran_order`. Object arrays, structured, complex and datetime dtypes are errors, as is
/// any mismatch between the shape and the number of data bytes.
pub fn parse_npy(bytes: &[u8]) -> Result<NpyArray, String> {
    const MAGIC: &[u8] = b"\x93NUMPY";
    if !bytes.starts_with(MAGIC) {
        let start = bytes.get(..bytes.len().min(MAGIC.len())).unwrap_or(&[]);
        return Err(format!("not an .npy array: starts with {start:02x?}, expected \\x93NUMPY"));
    }
    let mut r = Reader::at(bytes, MAGIC.len(), ".npy header");
    let major = r.u8()?;
    let minor = r.u8()?;
    let header_len = match (major, minor) {
        (1, 0) => usize::from(r.u16()?),
        (2 | 3, 0) => to_usize(u64::from(r.u32()?), "header length")?,
        _ => {
            return Err(format!(
                "unsupported .npy format version {major}.{minor} (supported: 1.0, 2.0, 3.0)"
            ));
        }
    };
    let raw_header = r.bytes(header_len)?;
    // Versions 1 and 2 store the header as latin-1, version 3 as UTF-8.
    let text = if major == 3 {
        String::from_utf8(raw_header.to_vec())
            .map_err(|_| "version 3.0 header is not valid UTF-8".to_string())?
    } else {
        raw_header.iter().map(|&b| char::from(b)).collect()
    };
    let header = parse_header(&text)?;
    let dtype = parse_descr(&header.descr)?;

    let count = header
        .shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| format!("shape {} has too many elements", fmt_shape(&header.shape)))?;
    let need = count.checked_mul(dtype.size).ok_or_else(|| {
        format!("shape {} of '{}' is too large", fmt_shape(&header.shape), header.descr)
    })?;
    let data = r.rest();
    if data.len() != need {
        return Err(format!(
            "data is {} bytes, but shape {} of '{}' needs {need}",
            data.len(),
            fmt_shape(&header.shape),
            header.descr
        ));
    }
    let shape = header.shape;
    match dtype.kind {
        Kind::Unicode | Kind::Bytes => {
            let mut strings = decode_strings(data, &dtype)?;
            if header.fortran {
                strings = fortran_to_c(strings, &shape)?;
            }
            Ok(NpyArray::Strings { shape, data: strings })
        }
        _ => {
            let mut numbers = decode_numbers(data, &dtype);
            if header.fortran {
                numbers = fortran_to_c(numbers, &shape)?;
            }
            Ok(NpyArray::Numbers { shape, data: numbers })
        }
    }
}

// ---------------------------------------------------------------------------------------
// Model layer
// ---------------------------------------------------------------------------------------

/// The fields of a squall model read from an .npz: matrices row-major as `Vec<Vec<f64>>`
/// (rows), names. Sizes are not cross-checked here; the caller validates the model as it does
/// for JSON model files.
#[derive(Debug, Clone, PartialEq)]
pub struct NpzModel {
    /// True unless a scalar `dt` entry is present.
    pub continuous: bool,
    /// Sample time in seconds, from the `dt` entry (discrete models only).
    pub dt: Option<f64>,
    /// State matrix, as rows.
    pub a: Vec<Vec<f64>>,
    /// Input matrix, as rows; one column per name in `inputs` (disturbances included).
    pub b: Vec<Vec<f64>>,
    /// Output matrix, as rows.
    pub c: Vec<Vec<f64>>,
    /// Feedthrough matrix, as rows, if the archive has a `D` entry.
    pub d: Option<Vec<Vec<f64>>>,
    /// State names (`x1..xn` from the rows of `A` when the entry is missing).
    pub states: Vec<String>,
    /// Input names, one per column of `B` (`u1..um` when the entry is missing).
    pub inputs: Vec<String>,
    /// Output names (`y1..yp` from the rows of `C` when the entry is missing).
    pub outputs: Vec<String>,
    /// Names of the inputs that are disturbance channels (empty when the entry is missing).
    pub disturbance_inputs: Vec<String>,
}

/// Entries a model .npz may hold.
const MODEL_ENTRIES: [&str; 9] =
    ["A", "B", "C", "D", "dt", "states", "inputs", "outputs", "disturbance_inputs"];

/// Largest matrix dimension accepted. A matrix with a zero dimension has no data bytes, so
/// without a cap a few-byte header could ask for 2^60 empty rows or generated names.
const MAX_DIM: usize = 1 << 20;

/// A 2-D numeric entry as rows, with its column count (needed when there are no rows).
struct Matrix {
    rows: Vec<Vec<f64>>,
    cols: usize,
}

fn matrix(name: &str, arr: NpyArray) -> Result<Matrix, String> {
    let NpyArray::Numbers { shape, data } = arr else {
        return Err(format!(
            "entry '{name}' must be a 2-D numeric array, found {}",
            describe(&arr)
        ));
    };
    let &[r, c] = shape.as_slice() else {
        return Err(format!(
            "entry '{name}' must be a 2-D array, found a {}-D array of shape {}",
            shape.len(),
            fmt_shape(&shape)
        ));
    };
    if r > MAX_DIM || c > MAX_DIM {
        return Err(format!(
            "entry '{name}' has shape {}; dimensions above {MAX_DIM} are not supported",
            fmt_shape(&shape)
        ));
    }
    if r.checked_mul(c) != Some(data.len()) {
        return Err(format!(
            "entry '{name}' has shape {} but {} elements",
            fmt_shape(&shape),
            data.len()
        ));
    }
    let rows =
        if c == 0 { vec![Vec::new(); r] } else { data.chunks(c).map(<[f64]>::to_vec).collect() };
    Ok(Matrix { rows, cols: c })
}

fn scalar(name: &str, arr: NpyArray) -> Result<f64, String> {
    match &arr {
        NpyArray::Numbers { data, .. } if data.len() == 1 => {
            data.first().copied().ok_or_else(|| format!("entry '{name}' is empty"))
        }
        _ => Err(format!(
            "entry '{name}' must be a numeric scalar (0-d or 1-element array), found {}",
            describe(&arr)
        )),
    }
}

fn names(name: &str, arr: NpyArray) -> Result<Vec<String>, String> {
    match arr {
        NpyArray::Strings { shape, data } if shape.len() == 1 => Ok(data),
        // `np.array([])` is float64, so an empty name list arrives as a numeric array.
        NpyArray::Numbers { shape, data } if shape.len() == 1 && data.is_empty() => Ok(Vec::new()),
        other => Err(format!(
            "entry '{name}' must be a 1-D array of strings, found {}",
            describe(&other)
        )),
    }
}

fn generated(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

/// Reads a squall model from an .npz archive.
///
/// Required entries: `A`, `B`, `C` (2-D numeric). Optional: `D` (2-D numeric), `dt`
/// (numeric scalar; its presence makes the model discrete), `states`, `inputs`, `outputs`,
/// `disturbance_inputs` (1-D string arrays). Missing `states`/`inputs`/`outputs` are generated
/// as `x1..xn` (rows of `A`), `u1..um` (columns of `B`), `y1..yp` (rows of `C`). Any other
/// entry, a repeated entry, or an entry of the wrong kind or dimensionality is an error naming
/// it.
pub fn model_from_npz(bytes: &[u8]) -> Result<NpzModel, String> {
    let mut found: BTreeMap<String, NpyArray> = BTreeMap::new();
    for (name, arr) in read_npz(bytes)? {
        if !MODEL_ENTRIES.contains(&name.as_str()) {
            return Err(format!(
                "unknown entry '{name}' in model .npz; allowed entries: {}",
                MODEL_ENTRIES.join(", ")
            ));
        }
        if found.contains_key(&name) {
            return Err(format!("entry '{name}' appears more than once in model .npz"));
        }
        found.insert(name, arr);
    }
    let mut take = |name: &str| found.remove(name);
    let required = |name: &str, arr: Option<NpyArray>| match arr {
        Some(arr) => matrix(name, arr),
        None => Err(format!("model .npz has no entry '{name}' (required: A, B, C)")),
    };
    let a = required("A", take("A"))?;
    let b = required("B", take("B"))?;
    let c = required("C", take("C"))?;
    let d = take("D").map(|arr| matrix("D", arr)).transpose()?;
    let dt = take("dt").map(|arr| scalar("dt", arr)).transpose()?;
    let mut name_list = |name: &str| take(name).map(|arr| names(name, arr)).transpose();
    let states = name_list("states")?.unwrap_or_else(|| generated("x", a.rows.len()));
    let inputs = name_list("inputs")?.unwrap_or_else(|| generated("u", b.cols));
    let outputs = name_list("outputs")?.unwrap_or_else(|| generated("y", c.rows.len()));
    let disturbance_inputs = name_list("disturbance_inputs")?.unwrap_or_default();
    Ok(NpzModel {
        continuous: dt.is_none(),
        dt,
        a: a.rows,
        b: b.rows,
        c: c.rows,
        d: d.map(|m| m.rows),
        states,
        inputs,
        outputs,
        disturbance_inputs,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "tests fail loudly on purpose")]
mod tests {
    use super::*;

    const MODEL_SAVEZ: &[u8] = include_bytes!("../../tests/data/npz/model_savez.npz");
    const MODEL_COMPRESSED: &[u8] = include_bytes!("../../tests/data/npz/model_compressed.npz");
    const MODEL_DISCRETE: &[u8] = include_bytes!("../../tests/data/npz/model_discrete.npz");
    const OBJECT_ARRAY: &[u8] = include_bytes!("../../tests/data/npz/object_array.npz");
    const TRUNCATED: &[u8] = include_bytes!("../../tests/data/npz/truncated.npz");
    const DTYPES: &[u8] = include_bytes!("../../tests/data/npz/dtypes.npz");
    const STREAMED: &[u8] = include_bytes!("../../tests/data/npz/streamed.npz");
    const ZIP64_FULL: &[u8] = include_bytes!("../../tests/data/npz/zip64_full.npz");
    const EXPECTED: &str = include_str!("../../tests/data/npz/expected.json");

    // --- a minimal JSON reader for expected.json: objects, arrays, strings, numbers, the
    // only things it holds (the module has no serde dependency) ---------------------------

    #[derive(Debug, Clone)]
    enum Json {
        Num(f64),
        Str(String),
        Arr(Vec<Json>),
        Obj(Vec<(String, Json)>),
    }

    impl Json {
        fn get(&self, key: &str) -> &Json {
            match self {
                Json::Obj(items) => {
                    &items.iter().find(|(k, _)| k == key).unwrap_or_else(|| panic!("no {key}")).1
                }
                _ => panic!("not an object looking up {key}"),
            }
        }
        fn arr(&self) -> &[Json] {
            match self {
                Json::Arr(v) => v,
                _ => panic!("not an array: {self:?}"),
            }
        }
        fn str(&self) -> &str {
            match self {
                Json::Str(s) => s,
                _ => panic!("not a string: {self:?}"),
            }
        }
        fn keys(&self) -> Vec<&str> {
            match self {
                Json::Obj(items) => items.iter().map(|(k, _)| k.as_str()).collect(),
                _ => panic!("not an object"),
            }
        }
    }

    struct JsonParser<'a> {
        s: &'a [u8],
        pos: usize,
    }

    impl JsonParser<'_> {
        fn ws(&mut self) {
            while self.s.get(self.pos).is_some_and(u8::is_ascii_whitespace) {
                self.pos += 1;
            }
        }
        fn eat(&mut self, lit: &str) -> bool {
            if self.s[self.pos..].starts_with(lit.as_bytes()) {
                self.pos += lit.len();
                true
            } else {
                false
            }
        }
        fn value(&mut self) -> Json {
            self.ws();
            let c = self.s[self.pos];
            match c {
                b'{' => {
                    self.pos += 1;
                    let mut items = Vec::new();
                    loop {
                        self.ws();
                        if self.eat("}") {
                            return Json::Obj(items);
                        }
                        let Json::Str(k) = self.value() else { panic!("key") };
                        self.ws();
                        assert!(self.eat(":"));
                        items.push((k, self.value()));
                        self.ws();
                        self.eat(",");
                    }
                }
                b'[' => {
                    self.pos += 1;
                    let mut items = Vec::new();
                    loop {
                        self.ws();
                        if self.eat("]") {
                            return Json::Arr(items);
                        }
                        items.push(self.value());
                        self.ws();
                        self.eat(",");
                    }
                }
                b'"' => {
                    self.pos += 1;
                    let mut out = Vec::new();
                    loop {
                        let c = self.s[self.pos];
                        self.pos += 1;
                        match c {
                            b'"' => return Json::Str(String::from_utf8(out).unwrap()),
                            b'\\' => {
                                let e = self.s[self.pos];
                                self.pos += 1;
                                match e {
                                    b'n' => out.push(b'\n'),
                                    b't' => out.push(b'\t'),
                                    b'u' => {
                                        let hex = std::str::from_utf8(&self.s[self.pos..][..4]);
                                        let cp = u32::from_str_radix(hex.unwrap(), 16).unwrap();
                                        self.pos += 4;
                                        let ch = char::from_u32(cp).unwrap();
                                        out.extend(ch.to_string().bytes());
                                    }
                                    other => out.push(other),
                                }
                            }
                            other => out.push(other),
                        }
                    }
                }
                _ => {
                    let start = self.pos;
                    while self.s.get(self.pos).is_some_and(|c| b"+-.eE0123456789".contains(c)) {
                        self.pos += 1;
                    }
                    Json::Num(
                        std::str::from_utf8(&self.s[start..self.pos]).unwrap().parse().unwrap(),
                    )
                }
            }
        }
    }

    fn expected_json() -> Json {
        JsonParser { s: EXPECTED.as_bytes(), pos: 0 }.value()
    }

    /// The expected array: `{"shape": [..], "data": ["<repr>", ..]}` or `"strings": [..]`.
    fn expected_array(j: &Json) -> NpyArray {
        let shape = j
            .get("shape")
            .arr()
            .iter()
            .map(|d| match d {
                Json::Num(n) => *n as usize,
                _ => panic!("shape"),
            })
            .collect();
        match j {
            Json::Obj(items) if items.iter().any(|(k, _)| k == "strings") => NpyArray::Strings {
                shape,
                data: j.get("strings").arr().iter().map(|s| s.str().to_string()).collect(),
            },
            _ => NpyArray::Numbers {
                shape,
                // Python repr() round-trips, and Rust's parse is correctly rounded: exact.
                data: j.get("data").arr().iter().map(|s| s.str().parse().unwrap()).collect(),
            },
        }
    }

    fn expected(group: &str, entry: &str) -> NpyArray {
        expected_array(expected_json().get(group).get(entry))
    }

    /// Exact (bitwise) comparison, so that -0.0 vs 0.0 or a rounding slip is caught.
    fn assert_same(got: &NpyArray, want: &NpyArray, ctx: &str) {
        match (got, want) {
            (
                NpyArray::Numbers { shape: gs, data: gd },
                NpyArray::Numbers { shape: ws, data: wd },
            ) => {
                assert_eq!(gs, ws, "{ctx}: shape");
                let gb: Vec<u64> = gd.iter().map(|x| x.to_bits()).collect();
                let wb: Vec<u64> = wd.iter().map(|x| x.to_bits()).collect();
                assert_eq!(gb, wb, "{ctx}: data {gd:?} vs {wd:?}");
            }
            _ => assert_eq!(got, want, "{ctx}"),
        }
    }

    fn rows_bits(rows: &[Vec<f64>]) -> Vec<Vec<u64>> {
        rows.iter().map(|r| r.iter().map(|x| x.to_bits()).collect()).collect()
    }

    fn expected_rows(group: &str, entry: &str) -> Vec<Vec<u64>> {
        let NpyArray::Numbers { shape, data } = expected(group, entry) else { panic!() };
        assert_eq!(shape.len(), 2);
        data.chunks(shape[1]).map(|r| r.iter().map(|x| x.to_bits()).collect()).collect()
    }

    fn expected_strings(group: &str, entry: &str) -> Vec<String> {
        let NpyArray::Strings { data, .. } = expected(group, entry) else { panic!() };
        data
    }

    fn check_named_model(m: &NpzModel, which: &str) {
        assert!(m.continuous, "{which}");
        assert!(m.dt.is_none(), "{which}");
        assert_eq!(rows_bits(&m.a), expected_rows("model", "A"), "{which}: A");
        assert_eq!(rows_bits(&m.b), expected_rows("model", "B"), "{which}: B");
        assert_eq!(rows_bits(&m.c), expected_rows("model", "C"), "{which}: C");
        assert_eq!(rows_bits(m.d.as_ref().unwrap()), expected_rows("model", "D"), "{which}: D");
        assert_eq!(m.states, expected_strings("model", "states"), "{which}");
        assert_eq!(m.states, ["u", "w", "θ"], "{which}");
        assert_eq!(m.inputs, ["de", "wg"], "{which}");
        assert_eq!(m.outputs, expected_strings("model", "outputs"), "{which}");
        assert_eq!(m.disturbance_inputs, ["wg"], "{which}");
    }

    /// A plain (classic, non-ZIP64) zip, as other writers produce: stored entries, or
    /// deflated ones with `deflate`.
    fn zip_with(entries: &[(&str, Vec<u8>)], deflate: bool) -> Vec<u8> {
        use std::io::Write;
        let method =
            if deflate { zip::CompressionMethod::Deflated } else { zip::CompressionMethod::Stored };
        let options = zip::write::SimpleFileOptions::default().compression_method(method);
        let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        for (name, data) in entries {
            w.start_file(*name, options).unwrap();
            w.write_all(data).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    fn zip_stored(entries: &[(&str, Vec<u8>)]) -> Vec<u8> {
        zip_with(entries, false)
    }

    /// Offset of the first central-directory header (signature `PK\x01\x02`).
    fn central_offset(bytes: &[u8]) -> usize {
        bytes.windows(4).position(|w| w == b"PK\x01\x02").unwrap()
    }

    /// Compression methods of every entry, from the `zip` crate's reading of the archive.
    fn methods(bytes: &[u8]) -> Vec<zip::CompressionMethod> {
        let archive = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
        (0..archive.len()).map(|i| archive.by_index_data(i).unwrap().compression()).collect()
    }

    /// An .npy v1.0 file with the given header dict text and data.
    fn npy_v(major: u8, header: &str, data: &[u8]) -> Vec<u8> {
        let mut out = b"\x93NUMPY".to_vec();
        out.extend([major, 0]);
        let mut h = header.to_string();
        h.push('\n');
        if major == 1 {
            out.extend((h.len() as u16).to_le_bytes());
        } else {
            out.extend((h.len() as u32).to_le_bytes());
        }
        out.extend(h.as_bytes());
        out.extend(data);
        out
    }

    fn npy(header: &str, data: &[u8]) -> Vec<u8> {
        npy_v(1, header, data)
    }

    fn f8(values: &[f64]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    fn matrix_npy(rows: usize, cols: usize) -> Vec<u8> {
        let data: Vec<f64> = (0..rows * cols).map(|i| i as f64).collect();
        npy(
            &format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({rows}, {cols}), }}"),
            &f8(&data),
        )
    }

    fn strings_npy(names: &[&str]) -> Vec<u8> {
        let width = names.iter().map(|n| n.chars().count()).max().unwrap_or(1).max(1);
        let mut data = Vec::new();
        for n in names {
            let mut units: Vec<u32> = n.chars().map(u32::from).collect();
            units.resize(width, 0);
            data.extend(units.iter().flat_map(|u| u.to_le_bytes()));
        }
        npy(
            &format!(
                "{{'descr': '<U{width}', 'fortran_order': False, 'shape': ({},), }}",
                names.len()
            ),
            &data,
        )
    }

    fn abc() -> Vec<(&'static str, Vec<u8>)> {
        vec![("A.npy", matrix_npy(2, 2)), ("B.npy", matrix_npy(2, 1)), ("C.npy", matrix_npy(1, 2))]
    }

    fn model_err(entries: &[(&str, Vec<u8>)]) -> String {
        model_from_npz(&zip_stored(entries)).unwrap_err()
    }

    // --- fixtures ------------------------------------------------------------------------

    #[test]
    fn savez_model_matches_expected() {
        // The fixture really has numpy's quirk: ZIP64 placeholders in the local header
        // (compressed size at offset 18) but a classic central directory.
        assert_eq!(MODEL_SAVEZ[18..22], [0xFF; 4]);
        assert!(methods(MODEL_SAVEZ).iter().all(|m| *m == zip::CompressionMethod::Stored));
        let cd = central_offset(MODEL_SAVEZ);
        assert_ne!(MODEL_SAVEZ[cd + 20..cd + 24], [0xFF; 4], "classic central directory");

        let entries = read_npz(MODEL_SAVEZ).unwrap();
        let names: Vec<&str> = entries.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            ["A", "B", "C", "D", "states", "inputs", "outputs", "disturbance_inputs"]
        );
        for (name, arr) in &entries {
            assert_same(arr, &expected("model", name), name);
        }
        check_named_model(&model_from_npz(MODEL_SAVEZ).unwrap(), "savez");
    }

    #[test]
    fn savez_compressed_model_matches_expected() {
        let deflated = methods(MODEL_COMPRESSED);
        assert!(deflated.iter().all(|m| *m == zip::CompressionMethod::Deflated), "{deflated:?}");
        check_named_model(&model_from_npz(MODEL_COMPRESSED).unwrap(), "savez_compressed");
        assert_eq!(read_npz(MODEL_COMPRESSED).unwrap(), read_npz(MODEL_SAVEZ).unwrap());
    }

    #[test]
    fn data_descriptor_entries_read() {
        // General-purpose flag bit 3 of the first local header: sizes follow the data.
        assert!(STREAMED[6] & 0x08 != 0, "fixture should use data descriptors");
        check_named_model(&model_from_npz(STREAMED).unwrap(), "streamed");
    }

    #[test]
    fn zip64_central_directory_and_end_record_read() {
        // The ZIP64 end record (PK\x06\x06) and its locator (PK\x06\x07) are there.
        assert!(ZIP64_FULL.windows(4).any(|w| w == b"PK\x06\x06"));
        assert!(ZIP64_FULL.windows(4).any(|w| w == b"PK\x06\x07"));
        check_named_model(&model_from_npz(ZIP64_FULL).unwrap(), "zip64_full");
    }

    #[test]
    fn discrete_fortran_float32_model_without_names() {
        let m = model_from_npz(MODEL_DISCRETE).unwrap();
        assert!(!m.continuous);
        assert_eq!(m.dt.map(f64::to_bits), Some(0.02f64.to_bits()));
        // A was stored in Fortran order; it must come back in rows (asymmetric, so a missed
        // transpose shows).
        assert_eq!(rows_bits(&m.a), expected_rows("model_discrete", "A"));
        assert_eq!(m.a[0][1].to_bits(), 0.1f64.to_bits());
        assert_eq!(m.a[1][0].to_bits(), (-0.05f64).to_bits());
        assert_eq!(rows_bits(&m.b), expected_rows("model_discrete", "B"));
        // float32 values widen exactly (0.1f32 is not 0.1f64).
        assert_eq!(rows_bits(&m.c), expected_rows("model_discrete", "C"));
        assert_eq!(m.c[0][1].to_bits(), f64::from(0.1f32).to_bits());
        assert!(m.d.is_none());
        assert_eq!(m.states, ["x1", "x2", "x3"]);
        assert_eq!(m.inputs, ["u1"]);
        assert_eq!(m.outputs, ["y1", "y2"]);
        assert!(m.disturbance_inputs.is_empty());
    }

    #[test]
    fn dtypes_match_expected() {
        let json = expected_json();
        let group = json.get("dtypes");
        let entries = read_npz(DTYPES).unwrap();
        let names: Vec<&str> = entries.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, group.keys());
        for (name, arr) in &entries {
            assert_same(arr, &expected_array(group.get(name)), name);
        }
    }

    #[test]
    fn object_array_is_rejected_by_name() {
        let err = read_npz(OBJECT_ARRAY).unwrap_err();
        assert!(err.contains("names.npy") && err.contains("object array"), "{err}");
        assert!(model_from_npz(OBJECT_ARRAY).is_err());
    }

    #[test]
    fn truncated_file_is_an_error() {
        let err = read_npz(TRUNCATED).unwrap_err();
        assert!(err.contains("end-of-central-directory") && err.contains("truncated"), "{err}");
        assert!(model_from_npz(TRUNCATED).is_err());
    }

    #[test]
    fn every_prefix_is_an_error_without_panicking() {
        for fixture in [MODEL_SAVEZ, MODEL_COMPRESSED, ZIP64_FULL] {
            for len in 0..fixture.len() {
                assert!(read_npz(&fixture[..len]).is_err(), "prefix {len}");
            }
        }
    }

    #[test]
    fn byte_flips_never_panic() {
        for fixture in [MODEL_SAVEZ, MODEL_COMPRESSED, DTYPES, STREAMED, ZIP64_FULL] {
            let mut errors = 0;
            for i in 0..500usize {
                let mut bytes = fixture.to_vec();
                let pos = (i * 7919 + 13) % bytes.len();
                bytes[pos] ^= [0x01, 0x80, 0xFF, 0x10][i % 4];
                // Ok or Err are both fine; only a panic fails the test.
                errors += usize::from(read_npz(&bytes).is_err());
                let _ = model_from_npz(&bytes);
            }
            assert!(errors > 0);
        }
    }

    #[test]
    fn npy_byte_flips_and_prefixes_never_panic() {
        // Bypass the CRC so that the .npy parser itself sees the damage.
        for (name, npy) in zip_entries(DTYPES).unwrap() {
            for len in 0..npy.len().min(300) {
                let _ = parse_npy(&npy[..len]);
            }
            for pos in 0..npy.len().min(200) {
                for mask in [0x01u8, 0x20, 0xFF] {
                    let mut bytes = npy.clone();
                    bytes[pos] ^= mask;
                    let _ = parse_npy(&bytes);
                }
            }
            assert!(parse_npy(&npy).is_ok(), "{name}");
        }
    }

    #[test]
    fn crc_mismatch_is_detected() {
        let needle = 0.123456789f64.to_le_bytes(); // A[0][0], stored uncompressed
        let pos = MODEL_SAVEZ.windows(8).position(|w| w == needle).unwrap();
        let mut bytes = MODEL_SAVEZ.to_vec();
        bytes[pos] ^= 1;
        let err = read_npz(&bytes).unwrap_err();
        assert!(err.contains("A.npy") && err.contains("CRC-32 mismatch"), "{err}");
    }

    #[test]
    fn unsupported_compression_method_is_named() {
        let cd = central_offset(MODEL_SAVEZ);
        let mut bytes = MODEL_SAVEZ.to_vec();
        bytes[cd + 10] = 12; // bzip2
        let err = read_npz(&bytes).unwrap_err();
        assert!(err.contains("A.npy") && err.contains("compression method 12"), "{err}");
    }

    #[test]
    fn garbage_is_not_a_zip() {
        assert!(read_npz(b"").unwrap_err().contains("not a zip"));
        let err = read_npz(&[0u8; 100]).unwrap_err();
        assert!(err.contains("not a zip") && err.contains("end-of-central-directory"), "{err}");
        let npy_not_zip = matrix_npy(1, 1);
        assert!(read_npz(&npy_not_zip).is_err());
    }

    #[test]
    fn classic_zip_and_names_without_suffix() {
        let zip = zip_stored(&[("A.npy", matrix_npy(1, 2)), ("raw", matrix_npy(2, 1))]);
        let entries = read_npz(&zip).unwrap();
        assert_eq!(entries[0].0, "A");
        assert_eq!(entries[1].0, "raw");
        let bad = zip_stored(&[("notes.txt", b"hello".to_vec())]);
        let err = read_npz(&bad).unwrap_err();
        assert!(err.contains("notes.txt") && err.contains("not an .npy"), "{err}");
    }

    #[test]
    fn declared_sizes_above_the_cap_are_refused_before_inflating() {
        // One stored entry whose central-directory sizes are patched to 1 GiB: refused from
        // the declaration alone, without reading (or allocating) anything.
        let mut bytes = zip_stored(&[("A.npy", matrix_npy(1, 1))]);
        let cd = central_offset(&bytes);
        let big = (1u32 << 30).to_le_bytes();
        bytes[cd + 20..cd + 24].copy_from_slice(&big);
        bytes[cd + 24..cd + 28].copy_from_slice(&big);
        let err = read_npz(&bytes).unwrap_err();
        assert!(err.contains("A.npy") && err.contains("refused"), "{err}");
    }

    #[test]
    fn deflate_stream_longer_than_declared_is_refused() {
        // A deflated entry of 64 KiB of zeros whose declared uncompressed size is patched to
        // 100 bytes: a bomb that lies about its size stops at the declared size + 1.
        let mut bytes = zip_with(&[("A.npy", vec![0u8; 1 << 16])], true);
        let cd = central_offset(&bytes);
        bytes[cd + 24..cd + 28].copy_from_slice(&100u32.to_le_bytes());
        let err = read_npz(&bytes).unwrap_err();
        assert!(err.contains("A.npy"), "{err}");
        // ... and one that inflates to less than declared is named as such.
        let mut bytes = zip_with(&[("A.npy", vec![0u8; 1 << 16])], true);
        let cd = central_offset(&bytes);
        bytes[cd + 24..cd + 28].copy_from_slice(&(1u32 << 17).to_le_bytes());
        let err = read_npz(&bytes).unwrap_err();
        assert!(err.contains("A.npy"), "{err}");
    }

    // --- .npy parsing ----------------------------------------------------------------------

    #[test]
    fn npy_versions_2_and_3_and_big_endian_scalar() {
        let header = "{'descr': '>f8', 'fortran_order': False, 'shape': (), }";
        for major in [1, 2, 3] {
            let arr = parse_npy(&npy_v(major, header, &(-2.5f64).to_be_bytes())).unwrap();
            assert_same(
                &arr,
                &NpyArray::Numbers { shape: vec![], data: vec![-2.5] },
                &format!("v{major}"),
            );
        }
        let err = parse_npy(&npy_v(4, header, &[0; 8])).unwrap_err();
        assert!(err.contains("version 4.0"), "{err}");
    }

    #[test]
    fn npy_python2_long_shape_and_double_quotes() {
        let arr = parse_npy(&npy(
            "{\"descr\": \"<i4\", \"fortran_order\": False, \"shape\": (2L,)}",
            &[1, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF],
        ))
        .unwrap();
        assert_same(&arr, &NpyArray::Numbers { shape: vec![2], data: vec![1.0, -1.0] }, "i4");
    }

    #[test]
    fn npy_fortran_2x3() {
        // Column-major [[1, 2, 3], [4, 5, 6]] is stored as 1 4 2 5 3 6.
        let data = f8(&[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        let arr =
            parse_npy(&npy("{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3), }", &data))
                .unwrap();
        let want = NpyArray::Numbers { shape: vec![2, 3], data: vec![1., 2., 3., 4., 5., 6.] };
        assert_same(&arr, &want, "fortran");
    }

    #[test]
    fn npy_header_errors_are_specific() {
        let cases: &[(&str, &[u8], &str)] = &[
            ("{'descr': '<f8', 'shape': (1,), }", &[0; 8], "lacks 'fortran_order'"),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'x': 1}",
                &[0; 8],
                "unexpected key 'x'",
            ),
            ("{'descr': '=f8', 'fortran_order': False, 'shape': (1,), }", &[0; 8], "native"),
            ("{'descr': '|f8', 'fortran_order': False, 'shape': (1,), }", &[0; 8], "byte order"),
            ("{'descr': '<c16', 'fortran_order': False, 'shape': (1,), }", &[0; 16], "complex"),
            ("{'descr': '<f16', 'fortran_order': False, 'shape': (1,), }", &[0; 16], "size 16"),
            ("{'descr': '|O', 'fortran_order': False, 'shape': (1,), }", &[0; 8], "object"),
            (
                "{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (1,), }",
                &[0; 8],
                "structured",
            ),
            ("{'descr': '<f8', 'fortran_order': False, 'shape': (5), }", &[0; 40], "tuple"),
            ("{'descr': '<f8', 'fortran_order': False, 'shape': (-1,), }", &[], "invalid dim"),
            ("{'descr': '<f8', 'fortran_order': 0, 'shape': (1,), }", &[0; 8], "True or False"),
            ("{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }", &[0; 8], "needs 16"),
            ("{'descr': '<f8', 'fortran_order': False, 'shape': (1,), }", &[0; 9], "needs 8"),
            ("{'descr': '<f8', 'fortran_order': False, 'shape': (1,)", &[0; 8], "header"),
            ("[1, 2]", &[], "not a dict"),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999, 99999999999, \
                 99999999999), }",
                &[],
                "too many",
            ),
        ];
        for (header, data, want) in cases {
            let err = parse_npy(&npy(header, data)).unwrap_err();
            assert!(err.contains(want), "{header}: {err}");
        }
        assert!(parse_npy(b"\x93NUMPX\x01\x00").unwrap_err().contains("not an .npy"));
        assert!(parse_npy(b"\x93NUMPY\x01\x00\xff\x00{").unwrap_err().contains("truncated"));
    }

    #[test]
    fn npy_deep_nesting_does_not_overflow_the_stack() {
        let header = format!("{}{}", "(".repeat(100_000), ")".repeat(100_000));
        let err = parse_npy(&npy(&header, &[])).unwrap_err();
        assert!(err.contains("nested deeper"), "{err}");
    }

    #[test]
    fn npy_strings_and_invalid_code_points() {
        let arr = parse_npy(&strings_npy(&["ab", "", "ŝ"])).unwrap();
        assert_eq!(
            arr,
            NpyArray::Strings {
                shape: vec![3],
                data: vec!["ab".to_string(), String::new(), "ŝ".to_string()]
            }
        );
        let err = parse_npy(&npy(
            "{'descr': '<U1', 'fortran_order': False, 'shape': (1,), }",
            &0xD800u32.to_le_bytes(),
        ))
        .unwrap_err();
        assert!(err.contains("0xd800"), "{err}");
    }

    // --- model layer ----------------------------------------------------------------------

    #[test]
    fn model_generates_names_and_accepts_empty_lists() {
        let mut entries = abc();
        // `np.array([])` is float64: accepted as an empty name list.
        entries.push((
            "disturbance_inputs.npy",
            npy("{'descr': '<f8', 'fortran_order': False, 'shape': (0,), }", &[]),
        ));
        let m = model_from_npz(&zip_stored(&entries)).unwrap();
        assert_eq!(m.states, ["x1", "x2"]);
        assert_eq!(m.inputs, ["u1"]);
        assert_eq!(m.outputs, ["y1"]);
        assert!(m.disturbance_inputs.is_empty());
        assert_eq!(rows_bits(&m.a), rows_bits(&[vec![0.0, 1.0], vec![2.0, 3.0]]));

        // No inputs at all: B is 2×0, i.e. two empty rows.
        let entries = vec![
            ("A.npy", matrix_npy(2, 2)),
            ("B.npy", matrix_npy(2, 0)),
            ("C.npy", matrix_npy(1, 2)),
            ("inputs.npy", strings_npy(&[])),
        ];
        let m = model_from_npz(&zip_stored(&entries)).unwrap();
        assert_eq!(m.b, vec![Vec::<f64>::new(); 2]);
        assert!(m.inputs.is_empty());
    }

    #[test]
    fn model_dt_as_one_element_array() {
        let mut entries = abc();
        entries.push((
            "dt.npy",
            npy("{'descr': '<f8', 'fortran_order': False, 'shape': (1,), }", &f8(&[0.5])),
        ));
        let m = model_from_npz(&zip_stored(&entries)).unwrap();
        assert!(!m.continuous);
        assert_eq!(m.dt.map(f64::to_bits), Some(0.5f64.to_bits()));
    }

    #[test]
    fn model_errors_name_the_entry() {
        let with = |extra: (&'static str, Vec<u8>)| {
            let mut e = abc();
            e.push(extra);
            e
        };
        let one_d = npy("{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }", &[0; 16]);

        let err = model_err(&[("A.npy", one_d.clone()), ("B.npy", matrix_npy(2, 1))]);
        assert!(err.contains("'A'") && err.contains("2-D") && err.contains("(2,)"), "{err}");

        let err = model_err(&with(("K.npy", matrix_npy(1, 1))));
        assert!(err.contains("unknown entry 'K'") && err.contains("disturbance_inputs"), "{err}");

        let err = model_err(&abc()[..2]);
        assert!(err.contains("no entry 'C'"), "{err}");

        let err = model_err(&with(("D.npy", strings_npy(&["a"]))));
        assert!(err.contains("'D'") && err.contains("string array"), "{err}");

        let err = model_err(&with(("dt.npy", one_d)));
        assert!(err.contains("'dt'") && err.contains("scalar"), "{err}");

        let err = model_err(&with(("states.npy", matrix_npy(1, 2))));
        assert!(err.contains("'states'") && err.contains("strings"), "{err}");

        // Zip writers refuse duplicate names; rename a second entry in place instead.
        let mut dup = zip_stored(&with(("Z.npy", matrix_npy(2, 2))));
        while let Some(p) = dup.windows(5).position(|w| w == b"Z.npy") {
            dup[p] = b'A';
        }
        let err = model_from_npz(&dup).unwrap_err();
        assert!(err.contains("A.npy") && err.contains("more than once"), "{err}");

        let huge_empty = npy(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (0, 1152921504606846976), }",
            &[],
        );
        let err = model_err(&[
            ("A.npy", matrix_npy(0, 0)),
            ("B.npy", huge_empty),
            ("C.npy", matrix_npy(0, 0)),
        ]);
        assert!(err.contains("'B'") && err.contains("not supported"), "{err}");
    }
}
