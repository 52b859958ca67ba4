//! The gRPC codec: prost's, except that a message that does not decode is the caller's
//! INVALID_ARGUMENT (naming the decoding error), not the INTERNAL that prost answers; and
//! the statuses tonic's framing answers before a message reaches the codec (a message cut
//! short, a bad compression flag, a length over the limit) told as the caller's error too.

use std::marker::PhantomData;
use tonic::Status;
use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder};
use tonic_prost::{ProstDecoder, ProstEncoder};

/// The codec of every generated service and client.
#[derive(Debug, Clone, Copy)]
pub struct WireCodec<T, U>(PhantomData<(T, U)>);

impl<T, U> Default for WireCodec<T, U> {
    fn default() -> Self {
        WireCodec(PhantomData)
    }
}

impl<T, U> Codec for WireCodec<T, U>
where
    T: prost::Message + Send + 'static,
    U: prost::Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = WireDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstEncoder::new(BufferSettings::default())
    }

    fn decoder(&mut self) -> Self::Decoder {
        WireDecoder(ProstDecoder::new(BufferSettings::default()))
    }
}

/// prost's decoder with its decoding failures answered as INVALID_ARGUMENT.
#[derive(Debug)]
pub struct WireDecoder<U>(ProstDecoder<U>);

impl<U: prost::Message + Default> Decoder for WireDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        self.0.decode(buf).map_err(|s| {
            if s.code() == tonic::Code::Internal {
                Status::invalid_argument(format!("malformed protobuf message: {}", s.message()))
            } else {
                s
            }
        })
    }

    fn buffer_settings(&self) -> BufferSettings {
        self.0.buffer_settings()
    }
}

/// A status tonic's message framing answered, as the caller's error: a message cut short
/// or with a bad compression flag is INVALID_ARGUMENT (tonic says INTERNAL), a message
/// longer than the limit RESOURCE_EXHAUSTED (tonic says OUT_OF_RANGE), as for REST's 413.
pub fn caller_status(s: Status) -> Status {
    let m = s.message();
    match s.code() {
        tonic::Code::Internal
            if m.starts_with("Unexpected EOF") || m.contains("invalid compression flag") =>
        {
            Status::invalid_argument(format!("truncated or malformed gRPC message: {m}"))
        }
        tonic::Code::OutOfRange if m.contains("decoded message length too large") => {
            Status::resource_exhausted(format!(
                "message exceeds the limit ({})",
                m.trim_start_matches("Error, decoded message length too large: ")
            ))
        }
        _ => s,
    }
}

/// [`caller_status`] on a whole response: a unary call's error travels in its headers
/// (a trailers-only response).
pub fn caller_response<B>(
    mut response: tonic::codegen::http::Response<B>,
) -> tonic::codegen::http::Response<B> {
    let Some(status) = Status::from_header_map(response.headers()) else {
        return response;
    };
    let (code, message) = (status.code(), status.message().to_string());
    let fixed = caller_status(status);
    if fixed.code() != code || fixed.message() != message {
        let headers = response.headers_mut();
        headers.remove("grpc-status");
        headers.remove("grpc-message");
        headers.remove("grpc-status-details-bin");
        let _ = fixed.add_header(headers);
    }
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_errors_are_the_callers() {
        let cut = caller_status(Status::internal("Unexpected EOF decoding stream."));
        assert_eq!(cut.code(), tonic::Code::InvalidArgument);
        let long = caller_status(Status::out_of_range(
            "Error, decoded message length too large: found 9000000 bytes, the limit is: 8388608 bytes",
        ));
        assert_eq!(long.code(), tonic::Code::ResourceExhausted);
        assert!(
            long.message().contains("exceeds the limit"),
            "{}",
            long.message()
        );
        // Our own statuses pass unchanged.
        let ours = caller_status(Status::internal("internal error: belief"));
        assert_eq!(ours.code(), tonic::Code::Internal);
        let response =
            caller_response(Status::internal("Unexpected EOF decoding stream.").into_http::<()>());
        let fixed = Status::from_header_map(response.headers()).unwrap();
        assert_eq!(fixed.code(), tonic::Code::InvalidArgument);
    }
}
