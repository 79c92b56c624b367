//! A Python pickle writer (protocol 3) for the few kinds RLBench's files hold: None, bools,
//! ints, floats, strings, lists, tuples, dicts, numpy arrays and plain objects (a class
//! created with `__new__` and its `__dict__` set, as pickle does for any object without
//! `__reduce__` of its own). No memo: every value is written out in full, which `pickle.load`
//! reads the same.

/// A Python value.
#[derive(Clone, Debug, PartialEq)]
pub enum Py {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    List(Vec<Py>),
    Tuple(Vec<Py>),
    /// A dict with string keys, in this order.
    Dict(Vec<(String, Py)>),
    /// A C-ordered little-endian float64 numpy array.
    F64Array {
        shape: Vec<usize>,
        data: Vec<f64>,
    },
    /// `module.name` created with `__new__`, its `__dict__` set to `state`.
    Object {
        module: String,
        name: String,
        state: Vec<(String, Py)>,
    },
}

const MARK: u8 = b'(';
const TUPLE: u8 = b't';
const EMPTY_TUPLE: u8 = b')';
const TUPLE1: u8 = 0x85;
const TUPLE3: u8 = 0x87;
const REDUCE: u8 = b'R';
const BUILD: u8 = b'b';
const NEWOBJ: u8 = 0x81;

fn global(out: &mut Vec<u8>, module: &str, name: &str) {
    out.push(b'c');
    out.extend_from_slice(module.as_bytes());
    out.push(b'\n');
    out.extend_from_slice(name.as_bytes());
    out.push(b'\n');
}

fn str_op(out: &mut Vec<u8>, s: &str) {
    out.push(b'X');
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn int_op(out: &mut Vec<u8>, v: i64) {
    if (0..=255).contains(&v) {
        out.extend_from_slice(&[b'K', v as u8]);
    } else if let Ok(v) = i32::try_from(v) {
        out.push(b'J');
        out.extend_from_slice(&v.to_le_bytes());
    } else {
        // LONG1: little-endian two's complement, 8 bytes.
        out.extend_from_slice(&[0x8a, 8]);
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn bytes_op(out: &mut Vec<u8>, b: &[u8]) {
    if b.len() < 256 {
        out.extend_from_slice(&[b'C', b.len() as u8]);
    } else {
        out.push(b'B');
        out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(b);
}

/// `numpy.dtype('f8')` as numpy pickles it.
fn f8_dtype(out: &mut Vec<u8>) {
    global(out, "numpy", "dtype");
    str_op(out, "f8");
    out.extend_from_slice(&[0x89, 0x88, TUPLE3, REDUCE]);
    out.push(MARK);
    int_op(out, 3);
    str_op(out, "<");
    out.extend_from_slice(b"NNN");
    int_op(out, -1);
    int_op(out, -1);
    int_op(out, 0);
    out.extend_from_slice(&[TUPLE, BUILD]);
}

fn write_value(out: &mut Vec<u8>, v: &Py) {
    match v {
        Py::None => out.push(b'N'),
        Py::Bool(b) => out.push(if *b { 0x88 } else { 0x89 }),
        Py::Int(i) => int_op(out, *i),
        Py::Float(f) => {
            out.push(b'G');
            out.extend_from_slice(&f.to_be_bytes());
        }
        Py::Str(s) => str_op(out, s),
        Py::List(items) => {
            out.push(b']');
            if !items.is_empty() {
                out.push(MARK);
                for i in items {
                    write_value(out, i);
                }
                out.push(b'e');
            }
        }
        Py::Tuple(items) => {
            if items.is_empty() {
                out.push(EMPTY_TUPLE);
            } else {
                out.push(MARK);
                for i in items {
                    write_value(out, i);
                }
                out.push(TUPLE);
            }
        }
        Py::Dict(items) => {
            out.push(b'}');
            if !items.is_empty() {
                out.push(MARK);
                for (k, v) in items {
                    str_op(out, k);
                    write_value(out, v);
                }
                out.push(b'u');
            }
        }
        Py::F64Array { shape, data } => {
            // numpy's ndarray.__reduce__: _reconstruct(ndarray, (0,), b'b') then
            // __setstate__((1, shape, dtype, is_fortran, raw bytes)).
            global(out, "numpy.core.multiarray", "_reconstruct");
            global(out, "numpy", "ndarray");
            int_op(out, 0);
            out.push(TUPLE1);
            bytes_op(out, b"b");
            out.extend_from_slice(&[TUPLE3, REDUCE]);
            out.push(MARK);
            int_op(out, 1);
            write_value(
                out,
                &Py::Tuple(shape.iter().map(|&n| Py::Int(n as i64)).collect()),
            );
            f8_dtype(out);
            out.push(0x89);
            let raw: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
            bytes_op(out, &raw);
            out.extend_from_slice(&[TUPLE, BUILD]);
        }
        Py::Object { module, name, state } => {
            global(out, module, name);
            out.extend_from_slice(&[EMPTY_TUPLE, NEWOBJ]);
            write_value(out, &Py::Dict(state.clone()));
            out.push(BUILD);
        }
    }
}

/// The pickle of `v` (protocol 3).
pub fn dumps(v: &Py) -> Vec<u8> {
    let mut out = vec![0x80, 3];
    write_value(&mut out, v);
    out.push(b'.');
    out
}

/// A float64 vector.
pub fn vector(data: &[f64]) -> Py {
    Py::F64Array {
        shape: vec![data.len()],
        data: data.to_vec(),
    }
}

/// A float64 matrix from rows.
pub fn matrix<const N: usize>(rows: &[[f64; N]]) -> Py {
    Py::F64Array {
        shape: vec![rows.len(), N],
        data: rows.iter().flatten().copied().collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_values_match_pythons_own_bytes() {
        // pickle.dumps(['close box', None, True, 3, -2, 70000, 0.5], protocol=3) without the
        // memo opcodes Python adds.
        let v = Py::List(vec![
            Py::Str("close box".into()),
            Py::None,
            Py::Bool(true),
            Py::Int(3),
            Py::Int(-2),
            Py::Int(70000),
            Py::Float(0.5),
        ]);
        let mut want = vec![0x80, 3, b']', b'('];
        want.extend_from_slice(b"X\x09\x00\x00\x00close box");
        want.extend_from_slice(
            b"N\x88K\x03J\xfe\xff\xff\xffJ\x70\x11\x01\x00G\x3f\xe0\x00\x00\x00\x00\x00\x00e.",
        );
        assert_eq!(dumps(&v), want);
    }

    #[test]
    fn a_large_int_is_long1() {
        let b = dumps(&Py::Int(1 << 40));
        assert_eq!(&b[2..4], &[0x8a, 8]);
        assert_eq!(i64::from_le_bytes(b[4..12].try_into().unwrap()), 1 << 40);
    }
}
