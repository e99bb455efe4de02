//! Accessors read by hand: every layout, count and byte range checked first and every value
//! charged to the file's budget before it is allocated; normalised integers and sparse
//! values decoded as the spec says.

use gltf::accessor::sparse::IndexType;
use gltf::accessor::{DataType, Dimensions};
use gltf::Accessor;

use super::data::{Bytes, Fallible};

/// Largest accessor we allocate for without a buffer to back it (a sparse accessor with no
/// buffer view can claim any count).
const MAX_UNBACKED_ELEMENTS: usize = 1 << 26;

/// An accessor's elements flattened (`count × components`), every byte range checked and the
/// values charged to the budget before they are allocated.
pub(super) fn read_components<T: Copy + Default>(
    accessor: &Accessor,
    data: &Bytes,
    decode: impl Fn(&[u8]) -> T,
) -> Fallible<Vec<T>> {
    let name = format!("accessor {}", accessor.index());
    let components = accessor.dimensions().multiplicity();
    let component_size = accessor.data_type().size();
    let element_size = components * component_size;
    let count = accessor.count();
    if count == 0 {
        return Err(format!("{name} has no elements"));
    }
    let values = count.saturating_mul(components);
    let mut out = Vec::new();
    match accessor.view() {
        Some(view) => {
            let bytes = data.view(&view).ok_or_else(|| {
                format!("{name}: buffer view {} is outside its buffer", view.index())
            })?;
            let stride = view.stride().unwrap_or(element_size);
            if stride < element_size {
                return Err(format!(
                    "{name}: stride {stride} < element size {element_size}"
                ));
            }
            let needed = (count - 1)
                .checked_mul(stride)
                .and_then(|n| n.checked_add(element_size))
                .and_then(|n| n.checked_add(accessor.offset()));
            if needed.is_none_or(|n| n > bytes.len()) {
                return Err(format!(
                    "{name}: {count} elements overrun buffer view {}",
                    view.index()
                ));
            }
            data.budget
                .charge(values, || format!("reading {name} ({count} elements)"))?;
            out.reserve(values);
            for i in 0..count {
                let start = accessor.offset() + i * stride;
                let element = bytes.get(start..start + element_size).unwrap_or_default();
                out.extend(element.chunks_exact(component_size).map(&decode));
            }
        }
        None => {
            if count > MAX_UNBACKED_ELEMENTS {
                return Err(format!("{name}: {count} elements without a buffer view"));
            }
            data.budget
                .charge(values, || format!("reading {name} ({count} elements)"))?;
            out.resize(values, T::default());
        }
    }
    if let Some(sparse) = accessor.sparse() {
        apply_sparse(
            &name,
            &sparse,
            data,
            components,
            component_size,
            &mut out,
            &decode,
        )?;
    }
    Ok(out)
}

fn apply_sparse<T>(
    name: &str,
    sparse: &gltf::accessor::sparse::Sparse,
    data: &Bytes,
    components: usize,
    component_size: usize,
    out: &mut [T],
    decode: &impl Fn(&[u8]) -> T,
) -> Fallible<()> {
    let n = sparse.count();
    let index_size = match sparse.indices().index_type() {
        IndexType::U8 => 1,
        IndexType::U16 => 2,
        IndexType::U32 => 4,
    };
    let element_size = components * component_size;
    let range = |view: gltf::buffer::View, offset: usize, size: usize| {
        let end = n.checked_mul(size)?.checked_add(offset)?;
        data.view(&view)?.get(offset..end)
    };
    let indices = range(
        sparse.indices().view(),
        sparse.indices().offset(),
        index_size,
    );
    let values = range(
        sparse.values().view(),
        sparse.values().offset(),
        element_size,
    );
    let (Some(indices), Some(values)) = (indices, values) else {
        return Err(format!(
            "{name}: sparse indices or values overrun their buffer views"
        ));
    };
    let elements = out.len() / components.max(1);
    for (index, value) in indices
        .chunks_exact(index_size)
        .zip(values.chunks_exact(element_size))
    {
        let i = decode_unsigned(index) as usize;
        if i >= elements {
            return Err(format!("{name}: sparse index {i} ≥ count {elements}"));
        }
        for (slot, c) in out[i * components..(i + 1) * components]
            .iter_mut()
            .zip(value.chunks_exact(component_size))
        {
            *slot = decode(c);
        }
    }
    Ok(())
}

/// Little-endian unsigned integer of 1, 2 or 4 bytes.
fn decode_unsigned(bytes: &[u8]) -> u32 {
    bytes
        .iter()
        .rev()
        .fold(0u32, |acc, &b| (acc << 8) | u32::from(b))
}

/// One component as a float, normalised integers mapped as the glTF spec says.
pub(super) fn decode_float(data_type: DataType, normalized: bool, b: &[u8]) -> f32 {
    let u = decode_unsigned(b);
    match (data_type, normalized) {
        (DataType::F32, _) => f32::from_bits(u),
        (DataType::I8, true) => (f32::from(u as u8 as i8) / 127.0).max(-1.0),
        (DataType::U8, true) => u as f32 / 255.0,
        (DataType::I16, true) => (f32::from(u as u16 as i16) / 32767.0).max(-1.0),
        (DataType::U16, true) => u as f32 / 65535.0,
        (DataType::I8, false) => f32::from(u as u8 as i8),
        (DataType::I16, false) => f32::from(u as u16 as i16),
        (_, _) => u as f32,
    }
}

pub(super) fn read_floats(
    accessor: &Accessor,
    data: &Bytes,
    dimensions: Dimensions,
) -> Fallible<Vec<f32>> {
    if accessor.dimensions() != dimensions {
        return Err(format!(
            "accessor {} is {:?}, expected {dimensions:?}",
            accessor.index(),
            accessor.dimensions()
        ));
    }
    let (data_type, normalized) = (accessor.data_type(), accessor.normalized());
    if data_type == DataType::U32 && normalized {
        return Err(format!("accessor {} is a normalised u32", accessor.index()));
    }
    read_components(accessor, data, |b| decode_float(data_type, normalized, b))
}

pub(super) fn read_vec3(accessor: &Accessor, data: &Bytes) -> Fallible<Vec<[f32; 3]>> {
    let flat = read_floats(accessor, data, Dimensions::Vec3)?;
    Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

pub(super) fn read_indices(accessor: &Accessor, data: &Bytes) -> Fallible<Vec<u32>> {
    let integer = matches!(
        accessor.data_type(),
        DataType::U8 | DataType::U16 | DataType::U32
    );
    if accessor.dimensions() != Dimensions::Scalar || !integer {
        return Err(format!(
            "index accessor {} must hold unsigned integer scalars",
            accessor.index()
        ));
    }
    read_components(accessor, data, decode_unsigned)
}

#[cfg(test)]
mod tests {
    //! Helpers only; whole files are built and loaded in `tests/io_gltf.rs`.
    use super::*;

    #[test]
    fn normalised_integers_follow_the_spec() {
        assert_eq!(decode_float(DataType::U8, true, &[255]), 1.0);
        assert_eq!(decode_float(DataType::I8, true, &[0x80]), -1.0);
        assert_eq!(decode_float(DataType::I16, true, &[0xff, 0x7f]), 1.0);
        assert_eq!(decode_float(DataType::U16, false, &[0x34, 0x12]), 4660.0);
        assert_eq!(
            decode_float(DataType::F32, false, &1.5f32.to_le_bytes()),
            1.5
        );
        assert_eq!(decode_unsigned(&[1, 2, 3, 4]), 0x0403_0201);
    }
}
