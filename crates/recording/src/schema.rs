//! ros2msg schemas of the sample types, generated from their field descriptions
//! (`ipc_types::schema`), in the concatenated form ROS 2 bags use: the type's own fields,
//! then each nested type after a line of '=' and `MSG: package/Name`.

use ipc_types::schema::{FieldType, Scalar, StructDesc};
use ipc_types::SAMPLE_TYPES;

/// The ROS 2 package the types are declared in: `teleimp/msg/EmgSample`.
pub const PACKAGE: &str = "teleimp";
/// MCAP schema encoding, message encoding and profile (RECORDING.md).
pub const SCHEMA_ENCODING: &str = "ros2msg";
pub const MESSAGE_ENCODING: &str = "cdr";
pub const PROFILE: &str = "ros2";

const SEPARATOR: &str =
    "================================================================================";

/// The MCAP schema name of a type: `teleimp/msg/NAME`.
pub fn schema_name(desc: &StructDesc) -> String {
    format!("{PACKAGE}/msg/{}", desc.name)
}

/// The sample type a schema name stands for, if it is one of this build's.
pub fn sample_type(schema_name: &str) -> Option<&'static StructDesc> {
    let name = schema_name.strip_prefix(PACKAGE)?.strip_prefix("/msg/")?;
    SAMPLE_TYPES.iter().find(|d| d.name == name)
}

fn scalar(s: Scalar) -> &'static str {
    match s {
        Scalar::U64 => "uint64",
        Scalar::I64 => "int64",
        Scalar::F64 => "float64",
    }
}

fn fields(desc: &StructDesc, out: &mut String, nested: &mut Vec<&'static StructDesc>) {
    for f in desc.fields {
        let ty = match f.ty {
            FieldType::Scalar(s) => scalar(s).to_string(),
            FieldType::Array(s, n) => format!("{}[{n}]", scalar(s)),
            FieldType::Struct(inner) => {
                if !nested.iter().any(|d| d.name == inner.name) {
                    nested.push(inner);
                }
                format!("{PACKAGE}/{}", inner.name)
            }
        };
        out.push_str(&ty);
        out.push(' ');
        out.push_str(f.name);
        out.push('\n');
    }
}

/// The ros2msg definition of `desc` with its nested types.
pub fn ros2msg(desc: &StructDesc) -> String {
    let mut out = String::new();
    let mut nested = Vec::new();
    fields(desc, &mut out, &mut nested);
    let mut i = 0;
    while i < nested.len() {
        let inner = nested[i];
        out.push_str(SEPARATOR);
        out.push_str(&format!("\nMSG: {PACKAGE}/{}\n", inner.name));
        fields(inner, &mut out, &mut nested);
        i += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::schema::Described;

    #[test]
    fn emg_sample_schema() {
        let text = ros2msg(&ipc_types::EmgSample::DESC);
        assert_eq!(
            text,
            format!(
                "teleimp/Header header\nfloat64[8] raw\n{SEPARATOR}\nMSG: teleimp/Header\n\
                 uint64 seq\nuint64 stamp_ns\nuint64 origin_ns\n"
            )
        );
        assert_eq!(
            schema_name(&ipc_types::EmgSample::DESC),
            "teleimp/msg/EmgSample"
        );
    }

    #[test]
    fn every_type_has_a_schema_and_is_found_by_name() {
        for desc in SAMPLE_TYPES {
            let text = ros2msg(desc);
            assert_eq!(
                text.matches("MSG: teleimp/Header").count(),
                1,
                "{}",
                desc.name
            );
            // One line per field of the type and of the header, plus the separator and MSG.
            assert_eq!(text.lines().count(), desc.fields.len() + 2 + 3);
            assert_eq!(sample_type(&schema_name(desc)), Some(desc));
        }
        assert!(ros2msg(&ipc_types::StiffnessEstimate::DESC).contains("float64[36] k_h\n"));
        assert!(ros2msg(&ipc_types::Heartbeat::DESC).contains("uint64[24] counters\n"));
        assert_eq!(sample_type("teleimp/msg/Header"), None);
        assert_eq!(sample_type("std_msgs/msg/String"), None);
        assert_eq!(sample_type("teleimp/msg/"), None);
    }
}
