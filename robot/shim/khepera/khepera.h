/*
 * Host shim of the libkhepera calls robot/khepera_server.c uses (signatures as in K-Team's
 * libkhepera 2.x: kb_khepera4.h, knet.h). On the robot the real <khepera/khepera.h> is used;
 * on a PC this header and kh4_shim.c stand in for it, so the very same server code runs against
 * the twin (`make -C robot host`, then `twin serve --robot-server c`).
 */
#ifndef KH4_SHIM_KHEPERA_H
#define KH4_SHIM_KHEPERA_H

typedef struct knet_dev_s knet_dev_t;

#define KNET_BUS_I2C 0x2   /* the bus K-Team's examples open the dsPic on */

enum kh4RegType {
  kh4RegIdle = 0,
  kh4RegSpeed = 1,
  kh4RegSpeedProfile = 2,
  kh4RegPosition = 3,
  kh4RegSOpenLoop = 4,
};

#define KH4_SPEED_TO_MM_S 0.6781   /* speed unit [mm/s], libkhepera kb_khepera4.h */

extern int kh4_init(int argc, char *argv[]);
extern void kh4_release(void);
extern knet_dev_t *knet_open(const char *device, int preferred_bus, int argc, char *argv[]);
extern void knet_close(knet_dev_t *dev);
extern int kh4_SetMode(int mode, knet_dev_t *dev);
extern int kh4_set_speed(int left, int right, knet_dev_t *dev);
extern int kh4_get_speed(int *left, int *right, knet_dev_t *dev);

#endif
