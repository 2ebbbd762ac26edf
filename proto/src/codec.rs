//! The protobuf codec of both services: prost's, except that a message that
//! does not decode is the sender's fault, INVALID_ARGUMENT naming the
//! message type, not INTERNAL (prost's default, which told a caller who had
//! sent garbage that the coordinator was broken).

use std::marker::PhantomData;

use prost::Message;
use tonic::Status;
use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder};
use tonic_prost::ProstEncoder;

/// prost's encoding, with undecodable input answered INVALID_ARGUMENT.
#[derive(Debug, Clone)]
pub struct GranfluxCodec<T, U> {
    _pd: PhantomData<(T, U)>,
}

impl<T, U> Default for GranfluxCodec<T, U> {
    fn default() -> Self {
        GranfluxCodec { _pd: PhantomData }
    }
}

impl<T, U> Codec for GranfluxCodec<T, U>
where
    T: Message + Send + 'static,
    U: Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = CheckedDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstEncoder::new(BufferSettings::default())
    }

    fn decoder(&mut self) -> Self::Decoder {
        CheckedDecoder { _pd: PhantomData }
    }
}

/// Decodes `U`; bytes that are not a `U` are INVALID_ARGUMENT.
#[derive(Debug, Clone)]
pub struct CheckedDecoder<U> {
    _pd: PhantomData<U>,
}

impl<U: Message + Default> Decoder for CheckedDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        U::decode(buf).map(Some).map_err(|e| {
            let name = std::any::type_name::<U>().rsplit("::").next().unwrap_or("message");
            Status::invalid_argument(format!("undecodable protobuf message (expected a {name}): {e}"))
        })
    }
}
