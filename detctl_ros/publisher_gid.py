"""Take a message together with the GID of the publisher that wrote it.

rclpy 7.1.6 (Jazzy) passes a subscription callback a MessageInfo with the source/received timestamps and
the sequence numbers only: the publisher's GID, which rmw fills in `rmw_message_info_t.publisher_gid` for
every sample, is dropped on the way to Python. The bridge needs it to apply commands from one publisher
only (sim_bridge.commander), so `GidTaker` calls `rcl_take` itself through ctypes, with the message type's
own C create / convert / destroy functions (the capsules rosidl generates for rclpy), and returns the
GID next to the message. The GID is the one `Node.get_publishers_info_by_topic` reports as `endpoint_gid`.

The struct layout is Jazzy's (rmw/types.h: two int64 timestamps, two uint64 sequence numbers, then
rmw_gid_t = {const char *implementation_identifier; uint8_t data[16]}, then bool from_intra_process). It
is checked on every take: the GID's implementation identifier must be the very pointer the
subscription's own rmw handle carries (both are the rmw implementation's identifier constant; compared as
addresses, so a different layout is detected without reading through a wrong pointer). Where
librcl cannot be loaded or the check fails, `GidTaker` falls back to rclpy's own take and reports
`publisher_gid` None (the caller then cannot tell publishers apart and says so).
"""
import ctypes
import os
import sys

GID_SIZE = 16  # RMW_GID_STORAGE_SIZE since ROS 2 Iron


class _Gid(ctypes.Structure):
    _fields_ = [('implementation_identifier', ctypes.c_void_p), ('data', ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64), ('reception_sequence_number', ctypes.c_uint64),
                ('publisher_gid', _Gid), ('from_intra_process', ctypes.c_bool)]


RCL_RET_OK, RCL_RET_SUBSCRIPTION_TAKE_FAILED = 0, 401


def _load_rcl():
    """librcl as this process already loaded it (a sourced ROS install), else the venv's copy."""
    for name in ('librcl.so', os.path.join(sys.prefix, 'lib', 'librcl.so')):
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            continue
        lib.rcl_take.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        lib.rcl_take.restype = ctypes.c_int
        lib.rcl_subscription_get_rmw_handle.argtypes = [ctypes.c_void_p]
        lib.rcl_subscription_get_rmw_handle.restype = ctypes.POINTER(ctypes.c_void_p)  # its first field
        return lib
    return None


def _capsule_function(capsule, restype, *argtypes, python=False):
    get = ctypes.pythonapi.PyCapsule_GetPointer
    get.restype, get.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    kind = ctypes.PYFUNCTYPE if python else ctypes.CFUNCTYPE
    return kind(restype, *argtypes)(get(capsule, None))


class GidTaker:
    """take() -> (message, info dict with 'publisher_gid' bytes or None) or None when nothing is queued.

    Call it where rclpy's `subscription.handle.take_message` would be called (the same handle is held)."""

    def __init__(self, subscription):
        self.sub = subscription
        self.why_not = ''
        self._lib = _load_rcl()
        if self._lib is None:
            self.why_not = 'librcl could not be loaded'
            return
        with subscription.handle:
            rmw_sub = self._lib.rcl_subscription_get_rmw_handle(subscription.handle.pointer)
        self.rmw = rmw_sub[0] if rmw_sub else None  # rmw_subscription_t.implementation_identifier
        if not self.rmw:
            self._lib, self.why_not = None, 'the subscription has no rmw handle'
            return
        support = type(subscription.msg_type)  # the generated metaclass holds the C functions
        try:
            self._create = _capsule_function(support._CREATE_ROS_MESSAGE, ctypes.c_void_p)
            self._destroy = _capsule_function(support._DESTROY_ROS_MESSAGE, None, ctypes.c_void_p)
            self._to_py = _capsule_function(support._CONVERT_TO_PY, ctypes.py_object, ctypes.c_void_p, python=True)
        except (AttributeError, ValueError) as e:
            self._lib, self.why_not = None, 'the message type has no C conversion functions (%s)' % e
        self._info = _MessageInfo()

    @property
    def identifies(self):
        """True while messages come with their publisher's GID."""
        return self._lib is not None

    def take(self):
        if self._lib is None:
            got = self.sub.handle.take_message(self.sub.msg_type, self.sub.raw)
            return None if got is None else (got[0], dict(got[1], publisher_gid=None))
        raw = self._create()
        try:
            with self.sub.handle:
                rc = self._lib.rcl_take(self.sub.handle.pointer, raw, ctypes.byref(self._info), None)
            if rc == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
                return None
            if rc != RCL_RET_OK:
                raise RuntimeError('rcl_take failed with %d on %s' % (rc, self.sub.topic_name))
            msg = self._to_py(raw)
        finally:
            self._destroy(raw)
        i = self._info
        info = {'source_timestamp': i.source_timestamp, 'received_timestamp': i.received_timestamp,
                'publication_sequence_number': i.publication_sequence_number,
                'reception_sequence_number': i.reception_sequence_number, 'publisher_gid': None}
        if i.publisher_gid.implementation_identifier == self.rmw:
            info['publisher_gid'] = bytes(i.publisher_gid.data)
        else:  # not the layout we expect: stop reading it (the message itself was taken by rcl correctly)
            self._lib = None
            self.why_not = ('rmw_message_info_t layout differs (publisher_gid identifier at %r, the rmw\'s at %r)'
                            % (i.publisher_gid.implementation_identifier, self.rmw))
        return msg, info
