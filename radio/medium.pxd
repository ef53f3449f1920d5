# Declarations only (the code is radio/medium.py): compiled, the radios, transmissions and
# frame events are extension types with C fields, and the medium's per-frame work reads them
# as C structs. Pure Python ignores this file.
cimport cython

cdef class Radio
cdef class Medium

cdef class Transmission:
    cdef public Radio sender
    cdef public object channel
    cdef public double start
    cdef public double end
    cdef public object bits
    cdef public object nbits
    cdef public object dst
    cdef public object kind

cdef class FrameEvent:
    cdef public Transmission tx
    cdef public object receiver
    cdef public object outcome
    cdef public double rss_dbm
    cdef public double sinr_db
    cdef public object mpdu

cdef class Radio:
    cdef public Medium medium
    cdef public object address, key, position, channel, pan
    cdef public object on_frame, on_ack, security, sniff
    cdef public double tx_gain
    cdef public object dsn
    cdef public double rx_start, rx_end, tx_start, tx_end
    cdef public object rx_window
    cdef public dict mean_mw_from
    cdef public object fading, errors

cdef class Medium:
    cdef dict __dict__
    cdef public object loop
    cdef public bint overhear
    cdef public object phy, _decode, budget
    cdef public double noise_mw, tx_power_dbm, bit_rate_bps, bandwidth_hz
    cdef public object _link_rng
    cdef public bint pan_scoped
    cdef public dict radios
    cdef public object _windows, listeners, _window_order, _on_air
    cdef public dict _links
    cdef public double _longest_airtime
    cdef public list observers
    cdef public dict sensors
    cdef public object frames_sent, frames_lost

    @cython.locals(mw=object, a=object, b=object)
    cpdef double mean_rx_mw(self, Radio tx, Radio rx)

    @cython.locals(rx=Radio, delivered_to_dst=bint)
    cpdef _deliver(self, Transmission tx)

    @cython.locals(other=Transmission, signal_mw=double, interference_mw=double,
                   overlap=double, sinr=double, rss_dbm=double, sinr_db=double)
    cpdef _receive(self, Transmission tx, Radio rx)

    @cython.locals(observer=object)
    cpdef _notify(self, FrameEvent event)

    @cython.locals(tx=Transmission, now=double, begin=double, airtime=double, horizon=double)
    cpdef double transmit(self, Radio sender, bits, nbits, dst, kind, start=*)

    @cython.locals(radio=Radio)
    cpdef dict _listening(self, channel, double t)

    cpdef schedule_window(self, Radio radio)
