//! The protobuf codec of every service and client of this crate: prost's, except that a message
//! that does not decode is `INVALID_ARGUMENT` — the sender's fault, which retrying cannot fix —
//! where prost's codec answers `INTERNAL` (which clients' retry policies treat as the server's,
//! possibly transient, failure). Encoding is prost's unchanged. Messages over the configured
//! size limit are refused by tonic before they reach the codec, with `OUT_OF_RANGE`
//! (docs/DISCRIMINATOR.md, docs/TRANSPORT.md).

use prost::Message;
use std::marker::PhantomData;
use tonic::Status;
use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder};
use tonic_prost::{ProstCodec, ProstDecoder, ProstEncoder};

/// [`ProstCodec`] with undecodable messages answered as `INVALID_ARGUMENT`.
#[derive(Debug, Clone)]
pub struct PegmarlCodec<T, U> {
    _pd: PhantomData<(T, U)>,
}

impl<T, U> Default for PegmarlCodec<T, U> {
    fn default() -> Self {
        PegmarlCodec { _pd: PhantomData }
    }
}

impl<T, U> Codec for PegmarlCodec<T, U>
where
    T: Message + Send + 'static,
    U: Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = InvalidArgumentDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstCodec::<T, U>::raw_encoder(BufferSettings::default())
    }

    fn decoder(&mut self) -> Self::Decoder {
        InvalidArgumentDecoder(ProstCodec::<T, U>::raw_decoder(BufferSettings::default()))
    }
}

/// prost's decoder, its decode errors turned into `INVALID_ARGUMENT`.
#[derive(Debug, Clone)]
pub struct InvalidArgumentDecoder<U>(ProstDecoder<U>);

impl<U: Message + Default> Decoder for InvalidArgumentDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        self.0.decode(buf).map_err(|status| {
            Status::invalid_argument(format!(
                "the message is not a valid protobuf encoding of its type: {}",
                status.message()
            ))
        })
    }

    fn buffer_settings(&self) -> BufferSettings {
        self.0.buffer_settings()
    }
}

/// A codec that sends its items as they are, bytes for bytes, and reads any answer as `()`:
/// what a client with a wrong schema, a corrupt message or a hostile sender puts on the wire.
/// For tests and probes of the services' handling of undecodable and oversized messages
/// (`tonic::client::Grpc::unary` / `client_streaming` with this codec).
#[derive(Debug, Clone, Copy, Default)]
pub struct RawBytesCodec;

impl Codec for RawBytesCodec {
    type Encode = Vec<u8>;
    type Decode = ();
    type Encoder = RawBytesCodec;
    type Decoder = RawBytesCodec;
    fn encoder(&mut self) -> Self::Encoder {
        RawBytesCodec
    }
    fn decoder(&mut self) -> Self::Decoder {
        RawBytesCodec
    }
}

impl tonic::codec::Encoder for RawBytesCodec {
    type Item = Vec<u8>;
    type Error = Status;
    fn encode(
        &mut self,
        item: Vec<u8>,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), Status> {
        use prost::bytes::BufMut;
        dst.put_slice(&item);
        Ok(())
    }
}

impl Decoder for RawBytesCodec {
    type Item = ();
    type Error = Status;
    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<()>, Status> {
        use prost::bytes::Buf;
        src.advance(src.remaining());
        Ok(Some(()))
    }
}
