; fertibench-fx3u.il -- the FX3U program fertibench drives (instruction list, GX Works2)
;
; PROGRAM VERSION 2.00: D215 holds K200. fertibench reads D215 when it connects and
; refuses a PLC that runs another version (devices/fx3u.py PROGRAM_VERSION; a test keeps
; the two equal). Change the K value below with any change to this listing.
;
; Hardware: FX3U-32MT (transistor outputs not used), FX3U-4DA-ADP as the first analog
; adapter (channel 1 = metering drive command, voltage mode, 0-4000 = 0-10 V; fertibench
; uses 0-2000 = 0-5 V), FX3U-485ADP-MB (Modbus RTU slave) or FX3U-ENET-P502 (Modbus TCP).
; Inputs: X0 press-roller sensor 1 (16 magnets), X1 press-roller sensor 2 (16 magnets),
; X2 meter-shaft Hall sensor (4 magnets). Set the Modbus device mapping so that holding
; register n is D n (the adapter's default MB mapping), station number = [devices.plc]
; device_id.
;
; Register map (devices/fx3u.py Fx3uRegisterMap; 32-bit values low word first):
;   written by the PC                       written by this program
;   D100     heartbeat (changes each cycle)  D200-201 wheel 1 pulses (C235)
;   D101     DA command, mode 1              D202-203 wheel 2 pulses (C236)
;   D102     mode 0 stop / 1 PC / 2 PID      D204-205 shaft pulses (I201)
;   D103     PID setpoint, 0.1 r/min         D206-207 last shaft edge period, 0.1 ms
;   D104     watchdog time [ms], 0 = 250     D208-209 PLC clock [ms]
;   D300-328 PID parameters (S3..S3+28)      D210     status: bit0 trip, bit1 clamp
;                                            D211     PID output (MV), DA raw
;                                            D212     DA raw actually applied
;                                            D213-214 time of the last shaft edge, 0.1 ms
;                                            D215     program version (K200 = 2.00)
;                                            D216-217 PLC clock [ms] at the last heartbeat change
;                                            D218-219 PLC clock [ms] at the last watchdog trip
; Scratch (never in the map): D20, D22-D23, D30, D230-D259; M10-M12, M20-M22, M30,
; M40-M55 (status word image).
;
; Divisions write quotient AND remainder (DIV 2 words, DDIV 4 words from the
; destination): every division below writes into scratch, then copies the quotient.

; ---- rung 0: power-up ------------------------------------------------------------
LD    M8002                 ; first scan
MOV   K0      D102          ; mode 0 (stop): the DA stays at 0 V until the PC asks
MOV   K0      D101
DMOVP K0      D250          ; 0.1 ms clock accumulator
RST   M30                   ; no shaft edge seen yet
EI                          ; enable interrupts (I201 below); M8052 stays off

; ---- rung 1: program version -----------------------------------------------------
LD    M8000
MOV   K200    D215

; ---- rung 2: PLC clock from the 0.1 ms ring counter D8099 (0..32767) --------------
LD    M8000
OUT   M8099                 ; run the 0.1 ms ring counter
LD    M8000
SUB   D8099   D252    D256  ; ticks since the last scan
LD<   D256    K0
ADD   D256    K32768  D256  ; the ring wrapped
LD    M8000
MOV   D8099   D252
MOV   D256    D244
MOV   K0      D245          ; as a 32-bit value
DADD  D250    D244    D250  ; D250-251: clock in 0.1 ms ticks (wraps at 2^32)
DDIV  D250    K10     D246  ; ms in D246-247, remainder D248-249
DMOV  D246    D208          ; PLC clock [ms]

; ---- rung 3: heartbeat watchdog, D104 ms (T200: 10 ms timer) ----------------------
LD    M8000
DIV   D104    K10     D22   ; preset in 10 ms units (remainder D23)
LD<=  D22     K4
MOV   K25     D22           ; unset (a PLC just powered up) or < 50 ms: 250 ms
LD<>  D100    D20
OUT   M10                   ; M10: the heartbeat changed this scan
LD    M8000
MOV   D100    D20
LD    M10
DMOV  D208    D216          ; stamp: PLC clock at the last heartbeat change
LDI   M10
OUT   T200    D22           ; times out after D104 ms without a change
LDP   T200
DMOV  D208    D218          ; stamp: PLC clock at the trip (trip time = D218 - D216)
LD    T200
SET   M11                   ; trip latches (status bit0)
LD    M10
AND=  D102    K0
RST   M11                   ; re-arm only: live heartbeat AND mode 0

; ---- rung 4: counters and the last edge ------------------------------------------
LD    M8000
OUT   C235    K2147483647   ; X0: wheel sensor 1
LD    M8000
OUT   C236    K2147483647   ; X1: wheel sensor 2
LD    M8000
DMOV  C235    D200
DMOV  C236    D202
DMOV  D254    D213          ; last shaft edge, 0.1 ms ticks (set by I201)

; ---- rung 5: PID process value in 0.1 r/min: n = 15 / T, T = D206 x 0.1 ms --------
LDD<> D206    K0
DDIV  K1500000 D206   D240  ; quotient D240-241, remainder D242-243
LDD=  D206    K0
DMOV  K0      D240          ; no period yet
LD    M8000
DSUB  D250    D254    D236  ; age of the last edge, 0.1 ms
LDD>  D236    K60000
DMOV  K0      D240          ; no edge for 6 s: the shaft stands still

; ---- rung 6: PLC-side PID (mode 2) ------------------------------------------------
LD=   D102    K2
ANI   M11
PID   D103    D240    D300    D211  ; SV, PV, parameters (ACT bit0 reverse, bit5 limits
                                    ; in S3+22/23), MV

; ---- rung 7: mode switch, clamp, DA and status ------------------------------------
LD    M8000
MOV   K0      D30           ; D30: the DA value of this scan
LD=   D102    K1
ANI   M11
MOV   D101    D30           ; mode 1: the PC's voltage
LD=   D102    K2
ANI   M11
MOV   D211    D30           ; mode 2: the PID's output
LD    M8000
ZCP   K0      K2000   D30     M20   ; M20 below, M21 inside, M22 above the raw range
LD    M20
MOV   K0      D30
LD    M22
MOV   K2000   D30
LD    M20
OR    M22
OUT   M12                   ; clamp active (status bit1)
LD    M8000
MOV   D30     D212          ; what is applied, for the PC to read back
MOV   D30     D8260         ; 4DA-ADP (first adapter) channel 1
LD    M11
OUT   M40
LD    M12
OUT   M41
LD    M8000
MOV   K4M40   D210          ; status word
FEND

; ---- interrupt: X2 rising edge (meter shaft) --------------------------------------
I201
LD    M8000
SUB   D8099   D252    D238  ; ticks since the last scan's clock update
LD<   D238    K0
ADD   D238    K32768  D238
LD    M8000
MOV   D238    D232
MOV   K0      D233
DADD  D250    D232    D234  ; now, 0.1 ms ticks
DINC  D204                  ; shaft pulses
LD    M30
DSUB  D234    D254    D206  ; edge-to-edge period (none before the second edge)
LD    M8000
DMOV  D234    D254          ; time of this edge
SET   M30
IRET
END
