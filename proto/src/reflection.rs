//! Server reflection (v1 and v1alpha) that lists exactly what a port serves: the one API
//! service given, `grpc.health.v1.Health` and both reflection services — not every service of
//! the crate's descriptor set (the discriminator's port does not serve the learner's ingest).

use tonic_reflection::server::{Builder, Error, v1, v1alpha};

/// Services every port of the project serves besides its API.
const COMMON: [&str; 3] = [
    "grpc.health.v1.Health",
    "grpc.reflection.v1.ServerReflection",
    "grpc.reflection.v1alpha.ServerReflection",
];

/// A builder with every descriptor a client may ask for and only the served names listed.
fn builder(api_service: &str) -> Builder<'static> {
    let mut b = Builder::configure()
        .register_encoded_file_descriptor_set(crate::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_reflection::pb::v1::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_reflection::pb::v1alpha::FILE_DESCRIPTOR_SET)
        // Registered above, so neither build adds its own (a duplicate file is an error).
        .include_reflection_service(false)
        .with_service_name(api_service);
    for name in COMMON {
        b = b.with_service_name(name);
    }
    b
}

/// The v1 and v1alpha reflection servers of a port that serves `api_service` (its full name,
/// e.g. `pegmarl.discriminator.v1.DiscriminatorService`), health and reflection.
#[allow(clippy::type_complexity)]
pub fn servers(
    api_service: &str,
) -> Result<
    (
        v1::ServerReflectionServer<impl v1::ServerReflection>,
        v1alpha::ServerReflectionServer<impl v1alpha::ServerReflection>,
    ),
    Error,
> {
    Ok((
        builder(api_service).build_v1()?,
        builder(api_service).build_v1alpha()?,
    ))
}
