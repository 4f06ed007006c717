/*
 * Host shim of the libkhepera calls robot/khepera_server.c uses. On the robot the real
 * <khepera/khepera.h> is used; on a PC this header and kh4_shim.c stand in for it, so the very
 * same server code runs against the twin (`make -C robot host`, then `twin serve --robot-server
 * c`) and compiles for the robot's ARM with Debian's cross compiler (`make -C robot cross`).
 *
 * Every declaration below is K-Team's, type for type (libkhepera 2.x: src/knet.h for the bus
 * constants and knet_open/knet_close, src/kb_khepera4.h for the kh4_* calls, the regulation
 * types and the unit constants); tests/test_robot_c_shim.py checks each against K-Team's
 * declaration, and `make -C robot cross` compiles the server against them for the robot's ARM.
 */
#ifndef KH4_SHIM_KHEPERA_H
#define KH4_SHIM_KHEPERA_H

typedef struct knet_dev_s knet_dev_t;

/* knet.h: K-Net busses. K-Team's examples open the dsPic on KNET_BUS_I2C. */
#define KNET_BUS_ANY -1
#define KNET_BUS_I2C 0
#define KNET_BUS_SPI 1
#define KNET_BUS_RS232 2

/* kb_khepera4.h: regulation types of kh4_SetMode. */
enum kh4RegType {
  kh4RegIdle = 0,
  kh4RegSpeed = 1,
  kh4RegSpeedProfile = 2,
  kh4RegPosition = 3,
  kh4RegSOpenLoop = 4,
};

/* kb_khepera4.h: robot constants. */
#define KH4_WHEELS_DISTANCE 105.4 /* [mm] */
#define KH4_PULSE_TO_MM 0.006781  /* one encoder pulse [mm] */
#define KH4_TIME_BTWN 10          /* [ms] the speed measurement's period */
#define KH4_SPEED_TO_MM_S 0.6781  /* one speed unit [mm/s] */

extern int kh4_init(int argc, char *argv[]);
extern void kh4_release(void);
extern knet_dev_t *knet_open(const char *device, int preferred_bus, int argc, char *argv[]);
extern void knet_close(knet_dev_t *dev);
extern int kh4_SetMode(int, knet_dev_t *);
extern int kh4_SetPositionMargin(int, knet_dev_t *);
extern int kh4_ConfigurePID(char, char, char, knet_dev_t *);
extern int kh4_SetSpeedProfile(char, char, char, char, int, knet_dev_t *);
extern int kh4_get_speed(int *, int *, knet_dev_t *);
extern int kh4_set_speed(int, int, knet_dev_t *);

#endif
