//! Field-by-field descriptions of the sample types, generated from their definitions by the
//! [`described!`](crate::described) macro that wraps each struct, so a tool that needs a
//! layout at run time (the recorder's ros2msg schemas) never restates it by hand.
//!
//! Only data: names, offsets, sizes and the scalar kind of every field, in declaration
//! order (which is offset order: the types are `#[repr(C)]`).

/// The scalar kinds a sample may hold (ARCHITECTURE.md, Samples).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    U64,
    I64,
    F64,
}

impl Scalar {
    /// Size in bytes.
    pub const fn size(self) -> usize {
        8
    }
}

/// The type of one field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    Scalar(Scalar),
    /// A fixed-length array of scalars.
    Array(Scalar, usize),
    /// A nested struct (the sample header).
    Struct(&'static StructDesc),
}

/// One field of a struct.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    /// Byte offset in the struct (`core::mem::offset_of!`).
    pub offset: usize,
    /// Size in bytes (`core::mem::size_of` of the field's type).
    pub size: usize,
    pub ty: FieldType,
}

/// A struct: its Rust name (also the last part of its iceoryx2 type name, `teleimp::NAME`),
/// its size and its fields in declaration order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StructDesc {
    pub name: &'static str,
    pub size: usize,
    pub fields: &'static [Field],
}

/// Implemented by [`described!`](crate::described) for every struct it wraps.
pub trait Described {
    const DESC: StructDesc;
}

/// The [`FieldType`] of a field's Rust type.
pub trait FieldKind {
    const TYPE: FieldType;
}

/// The scalar kinds, for arrays of them.
pub trait ScalarKind {
    const SCALAR: Scalar;
}

macro_rules! scalars {
    ($($t:ty => $s:ident),*) => {
        $(impl ScalarKind for $t {
            const SCALAR: Scalar = Scalar::$s;
        }
        impl FieldKind for $t {
            const TYPE: FieldType = FieldType::Scalar(Scalar::$s);
        })*
    };
}

scalars!(u64 => U64, i64 => I64, f64 => F64);

impl<T: ScalarKind, const N: usize> FieldKind for [T; N] {
    const TYPE: FieldType = FieldType::Array(T::SCALAR, N);
}

/// Defines a struct and its [`Described`] and [`FieldKind`] implementations from one
/// definition. Every field must be `pub`; attributes (derives, doc comments) pass through.
#[macro_export]
macro_rules! described {
    (
        $(#[$attr:meta])*
        pub struct $name:ident {
            $($(#[$fattr:meta])* pub $field:ident : $ty:ty),* $(,)?
        }
    ) => {
        $(#[$attr])*
        pub struct $name {
            $($(#[$fattr])* pub $field: $ty),*
        }

        impl $crate::schema::Described for $name {
            const DESC: $crate::schema::StructDesc = $crate::schema::StructDesc {
                name: stringify!($name),
                size: core::mem::size_of::<$name>(),
                fields: &[$($crate::schema::Field {
                    name: stringify!($field),
                    offset: core::mem::offset_of!($name, $field),
                    size: core::mem::size_of::<$ty>(),
                    ty: <$ty as $crate::schema::FieldKind>::TYPE,
                }),*],
            };
        }

        impl $crate::schema::FieldKind for $name {
            const TYPE: $crate::schema::FieldType =
                $crate::schema::FieldType::Struct(&<$name as $crate::schema::Described>::DESC);
        }
    };
}

/// How a struct's fields fail to tile it ([`check_tiling`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TilingError {
    /// A field does not start where the previous one ended (padding or reordering).
    Gap {
        field: String,
        offset: usize,
        expected: usize,
    },
    /// A field's size is not its type's.
    Size {
        field: String,
        size: usize,
        expected: usize,
    },
    /// A scalar not at a multiple of its size from the outermost struct's start.
    Misaligned {
        field: String,
        at: usize,
        align: usize,
    },
    /// The fields end before or after the struct.
    End {
        name: &'static str,
        end: usize,
        size: usize,
    },
}

impl core::fmt::Display for TilingError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Gap {
                field,
                offset,
                expected,
            } => write!(
                f,
                "{field} starts at byte {offset} instead of {expected} (padding or reordering)"
            ),
            Self::Size {
                field,
                size,
                expected,
            } => {
                write!(f, "{field} is {size} bytes, its type says {expected}")
            }
            Self::Misaligned { field, at, align } => {
                write!(f, "{field} at byte {at} is not aligned to {align} bytes")
            }
            Self::End { name, end, size } => {
                write!(
                    f,
                    "the fields of {name} end at byte {end}, the struct at {size}"
                )
            }
        }
    }
}

impl std::error::Error for TilingError {}

/// Checks that `desc`'s fields tile the struct: each starts where the previous one ended,
/// the last ends at the struct's size, and every scalar sits at a multiple of its size from
/// the start of the outermost struct (`base`). Such a struct's bytes are its plain-CDR
/// (XCDR1) encoding once a 4-byte encapsulation header precedes them (RECORDING.md).
pub fn check_tiling(desc: &StructDesc, base: usize) -> Result<(), TilingError> {
    let mut end = 0;
    for f in desc.fields {
        let field = || format!("{}.{}", desc.name, f.name);
        if f.offset != end {
            let (offset, expected) = (f.offset, end);
            return Err(TilingError::Gap {
                field: field(),
                offset,
                expected,
            });
        }
        let (scalar_size, expected) = match f.ty {
            FieldType::Scalar(s) => (s.size(), s.size()),
            FieldType::Array(s, n) => (s.size(), s.size() * n),
            FieldType::Struct(inner) => {
                check_tiling(inner, base + f.offset)?;
                (1, inner.size)
            }
        };
        if f.size != expected {
            return Err(TilingError::Size {
                field: field(),
                size: f.size,
                expected,
            });
        }
        if !(base + f.offset).is_multiple_of(scalar_size) {
            let (at, align) = (base + f.offset, scalar_size);
            return Err(TilingError::Misaligned {
                field: field(),
                at,
                align,
            });
        }
        end = f.offset + f.size;
    }
    if end != desc.size {
        return Err(TilingError::End {
            name: desc.name,
            end,
            size: desc.size,
        });
    }
    Ok(())
}
